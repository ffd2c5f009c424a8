"""Issue 15's acceptance table: success at 10 humans (test set, eval.test_preference) of the PPO stage and the
RLHF stage per seed, and their compliance on the per-episode drawn preferences (runs/issue15/eval_pref.sh).

    python runs/issue15/accept_table.py [outputs/issue15/accept/navidiff] [outputs/issue15/accept_pref]
"""
import json
import sys
from pathlib import Path

from table_cells import cell, mark as better

root = Path(sys.argv[1] if len(sys.argv) > 1 else "outputs/issue15/accept/navidiff")
pref = Path(sys.argv[2] if len(sys.argv) > 2 else "outputs/issue15/accept_pref")
METRICS = [("success_rate", "+"), ("social_score", "+"), ("preference_cost", "-"), ("distance_compliance", "+"),
           ("speed_error", "-"), ("side_compliance", "+")]


print("| seed | stage | tested | SR10 (test pref) | " + " | ".join(f"{k} (drawn prefs)" for k, _ in METRICS) + " |")
print("|---" * (4 + len(METRICS)) + "|")
for seed_dir in sorted(root.glob("seed*")):
    s = seed_dir.name
    ppo_t = json.loads((seed_dir / "pretrain" / "metrics.json").read_text())
    rl_t = json.loads((seed_dir / "metrics.json").read_text()) if (seed_dir / "metrics.json").exists() else None
    rows = {}
    for stage, test in (("ppo", ppo_t), ("rlhf", rl_t)):
        f = pref / s / stage / "metrics.json"
        rows[stage] = (test, json.loads(f.read_text())["settings"]["10"] if f.exists() else {})
    for stage in ("ppo", "rlhf"):
        test, p = rows[stage]
        if test is None:
            continue
        sr = test["settings"]["10"]["success_rate"]
        marks = [better(p, rows["ppo"][1], k, sign) if stage == "rlhf" else "" for k, sign in METRICS]
        print(f"| {s} | {stage} | {test.get('tested')} | {sr:.3f} | "
              + " | ".join(f"{cell(p, k)} {m}".strip() for (k, _), m in zip(METRICS, marks)) + " |")
