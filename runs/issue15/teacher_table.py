"""Issue 15 scope 5 with experiment=navidiff's RLHF stage on PPO (runs/issue15/teacher_arms.sh): per B-Pref teacher,
the fine-tuned policy's test success at 5 / 10 / 15 humans (500 episodes each at eval.test_preference), its
preference cost and compliance on the same 500 scenes at 10 humans with each episode's drawn preference ("better" /
"worse": 95 % intervals apart from the PPO stage's), and from the stage's last feedback round the share of the
teacher's stored labels that pick the segment with the higher true return and the learned reward's agreement with
the oracle on fresh pairs (beside the env reward's alone).

    python runs/issue15/teacher_table.py [seeds...]
"""
import csv
import sys
from pathlib import Path

from table_cells import arm_rows

O = Path("outputs/issue15")
TEACHERS = ["mistake", "noisy", "skip", "myopic", "equal"]
ARMS = ([("PPO stage", O / "accept/navidiff/seed{s}/pretrain", O / "accept_pref/seed{s}/ppo"),
         ("oracle", O / "rlhf_ppo/ppo_residual/seed{s}", O / "rlhf_ppo_pref/seed{s}/residual")]
        + [(t, O / f"rlhf_ppo/ppo_teacher_{t}/seed{{s}}", O / f"rlhf_ppo_pref/seed{{s}}/ppo_teacher_{t}") for t in TEACHERS])
METRICS = [("preference_cost", "-"), ("distance_compliance", "+"), ("speed_error", "-"), ("side_compliance", "+"),
           ("success_rate", "+")]
ROUND = ["rlhf_teacher_accuracy", "rlhf_oracle_agreement", "rlhf_env_agreement", "rlhf_success_share", "rlhf_collision_share"]


def last_round(run: Path) -> list[str]:
    """The last feedback round's ROUND values of a run's train.csv ("" where absent: the PPO stage, or a run
    from before the column)."""
    f = run / "train.csv"
    if not f.exists():
        return [""] * len(ROUND)
    rows = [r for r in csv.DictReader(f.open()) if r.get("rlhf_round")]
    return [f"{float(rows[-1][k]):.3f}" if rows and rows[-1].get(k) else "" for k in ROUND]


if __name__ == "__main__":
    print("| seed | teacher | tested | SR 5 / 10 / 15 (test) | "
          + " | ".join(f"{k} (drawn prefs, 10 humans)" for k, _ in METRICS)
          + " | labels right | oracle agreement | env reward alone | success share | collision share |")
    print("|---" * (9 + len(METRICS)) + "|")
    for row in arm_rows(ARMS, METRICS, sys.argv[1:] or ["0"], compare=True, extra=last_round):
        print(row)
