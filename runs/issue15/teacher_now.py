"""Issue 15 scope 5 on experiment=navidiff's RLHF stage as a pipeline run trained it (runs/issue15/arms.sh with the
teacher arms): per B-Pref teacher, the same stage from the same PPO checkpoint with 300 labels of that teacher; test
success at 5 / 10 / 15 humans, the drawn-preference evaluation at 10 humans (runs/issue15/eval_capped.sh; "better" /
"worse": 95 % intervals apart from the PPO stage's), and from the last feedback round the share of the teacher's
labels that pick the oracle's segment, the learned reward's agreement with the oracle on fresh pairs (the env reward
alone beside it) and the share of the round's compared segments that end in a success / collision.

    python runs/issue15/teacher_now.py nd_select_nokl128k [--tag _noselect] [seeds...] > runs/issue15/teacher_now.md
"""
import sys
from pathlib import Path

from table_cells import arm_rows, split_tag
from teacher_table import ROUND, last_round

TAG, ARGS = split_tag(sys.argv[1:])
NAME = ARGS[0]
C, P = f"outputs/issue14/capped/{NAME}", f"outputs/issue15/capped_pref/{NAME}"
TEACHERS = ["mistake", "noisy", "skip", "myopic", "equal"]
ARMS = ([("PPO stage", C + "/seed{s}/pretrain", P + TAG + "/seed{s}/ppo"),
         ("oracle", C + "/seed{s}", P + TAG + "/seed{s}/rlhf")]
        + [(t, f"{C}_{t}/seed{{s}}", f"{P}_{t}{TAG}/seed{{s}}/rlhf") for t in TEACHERS])
METRICS = [("success_rate", "+"), ("preference_cost", "-"), ("distance_compliance", "+"), ("speed_error", "-"),
           ("side_compliance", "+")]

print("| seed | teacher | tested | SR 5 / 10 / 15 (test) | " + " | ".join(f"{k} (drawn prefs, 10 humans)" for k, _ in METRICS)
      + " | " + " | ".join(ROUND) + " |")
print("|---" * (4 + len(METRICS) + len(ROUND)) + "|")
for row in arm_rows(ARMS, METRICS, ARGS[1:] or ["0"], compare=True, extra=last_round):
    print(row)
