"""Issue 15's acceptance with the speed cap on both stages (runs/issue15/eval_capped.sh): per seed, success at 10
humans on the test set (eval.test_preference) of the PPO stage and of the deploy-capped RLHF stage, and their
compliance on the per-episode drawn preferences; "better" / "worse": 95 % intervals apart from the PPO stage's.

    python runs/issue15/capped_table.py > runs/issue15/capped_table.md
    python runs/issue15/capped_table.py nd_mirror_side2 > runs/issue15/capped_table_nd_mirror_side2.md   # NAME=... eval_capped.sh
    python runs/issue15/capped_table.py nd_side2_cc nd_side2_h nd_side2_cc   # one run name per seed (0, 1, 2)
    python runs/issue15/capped_table.py nd_select --tag _noselect   # TAG=_noselect eval_capped.sh's folders
"""
import json
import sys
from pathlib import Path

from table_cells import cell, mark, split_tag

PPO = ["outputs/issue14/nd_ppo_base/seed0", "outputs/issue15/accept/navidiff/seed1/pretrain",
       "outputs/issue15/accept/navidiff/seed2/pretrain"]  # the RLHF stages' init_from
METRICS = [("success_rate", "+"), ("social_score", "+"), ("preference_cost", "-"), ("distance_compliance", "+"),
           ("speed_error", "-"), ("side_compliance", "+")]

print("| seed | stage | tested | SR10 (test pref) | " + " | ".join(f"{k} (drawn prefs)" for k, _ in METRICS) + " |")
print("|---" * (4 + len(METRICS)) + "|")
TAG, ARGS = split_tag(sys.argv[1:])
NAMES = ARGS or ["navidiff"]
if len(NAMES) not in (1, len(PPO)):
    sys.exit(f"give one run name or one per seed ({len(PPO)}), got {NAMES}")
for s, ppo in enumerate(PPO):
    NAME = NAMES[s % len(NAMES)]
    rlhf = Path(f"outputs/issue14/capped/{NAME}/seed{s}")
    ppo = ppo if NAME == "navidiff" else rlhf / "pretrain"
    pref = Path("outputs/issue15/capped_pref") / ("" if NAME == "navidiff" else NAME + TAG) / f"seed{s}"
    rows = {}
    for stage, run in (("ppo", Path(ppo)), ("rlhf", rlhf)):
        test = json.loads((run / "metrics.json").read_text())
        f = pref / stage / "metrics.json"
        rows[stage] = (test, json.loads(f.read_text())["settings"]["10"] if f.exists() else {})
    swapped = (Path(ppo) / "policy_habit.pt").exists()  # eval_capped.sh evaluated the swapped PPO policy
    for stage in ("ppo", "rlhf"):
        test, drawn = rows[stage]
        tested = "policy_habit.pt (swapped side; SR10: policy.pt)" if stage == "ppo" and swapped else test.get("tested", "policy.pt")
        marks = [mark(drawn, rows["ppo"][1], k, sign) if stage == "rlhf" else "" for k, sign in METRICS]
        print(f"| {s} | {stage} | {tested} | {test['settings']['10']['success_rate']:.3f} | "
              + " | ".join(f"{cell(drawn, k)} {m}".strip() for (k, _), m in zip(METRICS, marks)) + " |")
