"""Issue 15 with the RLHF stage on PPO (runs/issue15/ppo_arms.sh, eval_ppo_arms.sh): per seed the PPO stage and the
same fine-tuning on the learned reward (RLHF), the teachers' true reward (oracle) and the env reward, and the learned
reward at lr 3e-4 and with Adam's moments carried from the PPO stage (algo.init_optimizer), and the two controls at lr
3e-4; test success at
5 / 10 / 15 humans (500 episodes each at eval.test_preference) and, on the same 500 scenes at 10 humans with each
episode's drawn preference, the preference cost and compliance metrics; "better" / "worse": the 95 % intervals do not
overlap those of the PPO stage.

    python runs/issue15/ppo_table.py [seeds...]
"""
import sys
from pathlib import Path

from table_cells import arm_rows

O = Path("outputs/issue15")
ARMS = [("PPO stage", O / "accept/navidiff/seed{s}/pretrain", O / "accept_pref/seed{s}/ppo"),
        ("RLHF (learned reward)", O / "rlhf_ppo/ppo_residual/seed{s}", O / "rlhf_ppo_pref/seed{s}/residual"),
        ("true reward (oracle)", O / "rlhf_ppo/ppo_oracle/seed{s}", O / "rlhf_ppo_pref/seed{s}/oracle"),
        ("env reward", O / "rlhf_ppo/ppo_env/seed{s}", O / "rlhf_ppo_pref/seed{s}/env"),
        ("RLHF, lr 3e-4", O / "rlhf_ppo/ppo_lr3e-4_residual/seed{s}", O / "rlhf_ppo_pref/seed{s}/lr3e-4_residual"),
        ("RLHF, Adam from the PPO stage", O / "rlhf_ppo/ppo_adam_residual/seed{s}", O / "rlhf_ppo_pref/seed{s}/adam_residual"),
        ("true reward, lr 3e-4", O / "rlhf_ppo/ppo_lr3e-4_oracle/seed{s}", O / "rlhf_ppo_pref/seed{s}/lr3e-4_oracle"),
        ("env reward, lr 3e-4", O / "rlhf_ppo/ppo_lr3e-4_env/seed{s}", O / "rlhf_ppo_pref/seed{s}/lr3e-4_env")]
METRICS = [("preference_cost", "-"), ("distance_compliance", "+"), ("speed_error", "-"), ("side_compliance", "+"),
           ("social_score", "+"), ("success_rate", "+")]


print("| seed | arm | tested | SR 5 / 10 / 15 (test) | " + " | ".join(f"{k} (drawn prefs, 10 humans)" for k, _ in METRICS)
      + " |")
print("|---" * (4 + len(METRICS)) + "|")
for row in arm_rows(ARMS, METRICS, sys.argv[1:] or ["0", "1", "2"], compare=True):
    print(row)
