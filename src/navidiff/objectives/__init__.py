"""Loss factories around TorchRL objectives (PPO now; SAC and the preference loss later)."""
from __future__ import annotations

from navidiff.objectives.ppo import frames_per_batch, make_ppo_loss, normalize_advantage

__all__ = ["frames_per_batch", "make_ppo_loss", "normalize_advantage"]
