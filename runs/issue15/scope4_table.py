"""Issue 15 scope 4 per seed: PPO stage, and the same SAC stage on the env reward, the teachers' true reward and
the learned reward (the acceptance run); test success at 10 humans and the drawn-preference evaluation.

    python runs/issue15/scope4_table.py [seeds...]
"""
import sys
from pathlib import Path

from table_cells import arm_rows

O = Path("outputs/issue15")
ARMS = [("PPO stage", O / "accept/navidiff/seed{s}/pretrain", O / "accept_pref/seed{s}/ppo"),
        ("SAC on env reward", O / "scope4/ctl_env/seed{s}", O / "scope4_pref/seed{s}/env"),
        ("SAC on true reward (oracle)", O / "scope4/ctl_oracle/seed{s}", O / "scope4_pref/seed{s}/oracle"),
        ("SAC on learned reward (RLHF)", O / "accept/navidiff/seed{s}", O / "accept_pref/seed{s}/rlhf")]
KEYS = ["preference_cost", "distance_compliance", "speed_error", "side_compliance", "social_score"]


print("| seed | arm | tested | SR 5 / 10 / 15 (test) | " + " | ".join(KEYS) + " (drawn prefs, 10 humans) |")
print("|---" * (4 + len(KEYS)) + "|")
for row in arm_rows(ARMS, [(k, "") for k in KEYS], sys.argv[1:] or ["1"], compare=False):
    print(row)
