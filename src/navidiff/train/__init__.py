"""Training loops (explicit, torchrl sota-implementations style), checkpoints and run loggers."""
from __future__ import annotations

from navidiff.train.checkpoint import atomic_save, load_checkpoint
from navidiff.train.logging import CSVWriter, RunLogger, make_logger
from navidiff.train.loop import VALIDATION_SEED_BASE, validate, validation_seed
from navidiff.train.on_policy import run_ppo

__all__ = [
    "CSVWriter",
    "RunLogger",
    "VALIDATION_SEED_BASE",
    "atomic_save",
    "load_checkpoint",
    "make_logger",
    "run_ppo",
    "validate",
    "validation_seed",
]
