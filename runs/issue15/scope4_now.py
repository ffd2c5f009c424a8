"""Issue 15 scope 4 on experiment=navidiff's RLHF stage as a pipeline run trained it (runs/issue15/arms.sh): per seed,
its PPO stage, the stage on the learned reward (the pipeline run), on the teachers' true reward (oracle) and on the
env reward, all from the same PPO checkpoint; test success at 5 / 10 / 15 humans, the drawn-preference evaluation at
10 humans (runs/issue15/eval_capped.sh); "better" / "worse": 95 % intervals apart from the PPO stage's.

    python runs/issue15/scope4_now.py nd_kl_lr1e4_128k [seeds...] > runs/issue15/scope4_now.md
    python runs/issue15/scope4_now.py nd_select_nokl128k --tag _noselect   # TAG=_noselect eval_capped.sh's folders
"""
import sys

from table_cells import arm_rows, split_tag

TAG, ARGS = split_tag(sys.argv[1:])
NAME = ARGS[0]
C, P = f"outputs/issue14/capped/{NAME}", f"outputs/issue15/capped_pref/{NAME}"
ARMS = [("PPO stage", C + "/seed{s}/pretrain", P + TAG + "/seed{s}/ppo"),
        ("RLHF (learned reward)", C + "/seed{s}", P + TAG + "/seed{s}/rlhf"),
        ("true reward (oracle)", C + "_oracle/seed{s}", P + "_oracle" + TAG + "/seed{s}/rlhf"),
        ("env reward", C + "_env/seed{s}", P + "_env" + TAG + "/seed{s}/rlhf")]
METRICS = [("success_rate", "+"), ("preference_cost", "-"), ("distance_compliance", "+"), ("speed_error", "-"),
           ("side_compliance", "+"), ("social_score", "+")]

print("| seed | arm | tested | SR 5 / 10 / 15 (test) | " + " | ".join(k for k, _ in METRICS) + " (drawn prefs, 10 humans) |")
print("|---" * (4 + len(METRICS)) + "|")
for row in arm_rows(ARMS, METRICS, ARGS[1:] or ["0", "1", "2"], compare=True):
    print(row)
