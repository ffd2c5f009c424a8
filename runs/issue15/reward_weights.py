"""The learned reward's per-step weights on (gap shortfall m, speed deviation, wrong-side flag) in RLHF checkpoints
(the linear residual model of experiment=navidiff; runs trained before train.csv logged rlhf_weight_*).

    python runs/issue15/reward_weights.py outputs/issue14/capped/<name>/seed<N>/checkpoint.pt ...
"""
from __future__ import annotations

import sys

from navidiff.rlhf.reward_model import RewardModel
from navidiff.train.checkpoint import load_checkpoint

for path in sys.argv[1:]:
    ckpt = load_checkpoint(path)
    state = ckpt.get("feedback") or {}
    if "model" not in state:
        print(f"{path}: no feedback state (not an RLHF checkpoint)")
        continue
    weights = RewardModel.from_state_dict(state["model"]).linear_weights()
    shown = "not linear" if weights is None else " / ".join(f"{float(w):+.3f}" for w in weights)
    print(f"{path}: iteration {ckpt['iteration']}, rounds {state['rounds']}, weights dist / speed / side {shown}")
