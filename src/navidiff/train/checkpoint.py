"""Training checkpoints, written atomically.

A checkpoint (``<run_dir>/checkpoint.pt``) is one ``torch.save`` dict (:data:`CHECKPOINT_KEYS`):
actor / critic / optimizer state dicts, ``iteration`` and ``frames`` done, the torch RNG state,
the env generator state, the minibatch-sampler generator state, the logger position, the best
validation success, the wall-clock seconds so far and the composed config. It is written to
``checkpoint.pt.tmp`` and moved over the old one with ``os.replace``, so a run killed at any
moment leaves either the previous or the new checkpoint, never a torn file.

The deployable ``policy.pt`` is `navidiff.deploy.DeployPolicy`; the action frame lives in
`navidiff.envs.action_frame`.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Mapping

import torch

from navidiff.files import read_file

__all__ = ["CHECKPOINT_KEYS", "CHECKPOINT_VERSION", "atomic_save", "checkpoint_digest", "load_checkpoint", "read_file",
           "report_resume", "state_digest", "warm_start"]

CHECKPOINT_KEYS = (
    "actor", "critic", "optimizer", "iteration", "frames", "torch_rng", "env_rng", "sampler_rng",
    "logger", "best_success", "seconds", "wall_seconds", "config", "version",
)
CHECKPOINT_VERSION = 1


def atomic_save(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to ``path.tmp``, fsync, then ``os.replace`` onto ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _feed(h: Any, obj: Any) -> None:
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    elif isinstance(obj, Mapping) or hasattr(obj, "items") and hasattr(obj, "keys"):
        items = obj.items(True, True) if hasattr(obj, "batch_size") else obj.items()  # a TensorDict: its leaves
        for k, v in sorted(items, key=lambda kv: str(kv[0])):
            h.update(f"K{k}".encode())
            _feed(h, v)
    elif isinstance(obj, (list, tuple)):
        h.update(f"L{len(obj)}".encode())
        for v in obj:
            _feed(h, v)
    else:
        h.update(f"V{obj!r}".encode())


def state_digest(**parts: Any) -> str:
    """SHA-256 (first 16 hex digits) of nested state: state dicts, optimizer states, RNG states, a replay
    buffer's TensorDict. A resumed run prints the digest of its live objects after restoring them, so a
    test (or a user) can check it against the digest of the ``checkpoint.pt`` it resumed from."""
    h = hashlib.sha256()
    _feed(h, parts)
    return h.hexdigest()[:16]


def checkpoint_digest(snapshot: Mapping[str, Any]) -> str:
    """`state_digest` of what a checkpoint restores: a loaded ``checkpoint.pt`` or a run's live snapshot
    (the same keys; the file's ``config`` and ``version`` are not state and are left out)."""
    return state_digest(**{k: v for k, v in snapshot.items() if k not in ("config", "version")})


def report_resume(path: Path, snapshot: Mapping[str, Any]) -> None:
    """Prints where a run resumed and the digest of its restored live state (`checkpoint_digest`)."""
    print(f"resumed {path} at iteration {snapshot['iteration']} ({snapshot['frames']} frames); "
          f"restored state digest {checkpoint_digest(snapshot)}", flush=True)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Loads a training checkpoint; raises naming the path when missing, unreadable or not a navidiff checkpoint."""
    path = Path(path)
    ckpt = read_file(path, "checkpoint")
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(ckpt, Mapping) or k not in ckpt]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r}: not a navidiff training checkpoint (missing {missing})")
    return dict(ckpt)


def warm_start(path: str | Path, modules: Mapping[str, torch.nn.Module]) -> dict[str, Any]:
    """Loads the named state dicts of checkpoint ``path`` into ``modules`` (e.g. ``{"actor": actor}``).

    Only weights move: optimizer, counters and RNG states stay those of the new run. A module whose
    parameters do not fit (another model config) raises naming the checkpoint, the module and the
    mismatching keys. Returns the checkpoint (its ``config``, ``frames`` ... describe the source run).
    """
    ckpt = load_checkpoint(path)
    for name, module in modules.items():
        theirs, ours = ckpt[name], module.state_dict()
        bad = sorted(set(theirs) ^ set(ours)) + sorted(k for k in set(theirs) & set(ours)
                                                      if theirs[k].shape != ours[k].shape)
        if bad:
            raise ValueError(f"train.init_from={str(path)!r}: its {name} does not fit this model config "
                             f"(keys or shapes differ: {bad[:5]}{' ...' if len(bad) > 5 else ''}); "
                             "use the same model.* settings as the source run")
        module.load_state_dict(theirs)
    return ckpt
