"""Hydra config -> `CrowdNavEnv` (+ robot-centric frame and history window).

The root config (conf/config.yaml) holds the env node ``env`` (= `EnvConfig`, reward included) and
the runtime fields ``seed``, ``device``, ``dtype``, ``batch_size``, ``threads`` and ``history``.
``history`` is not part of `EnvConfig` (the simulator never sees it), so it lives at the root.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import Compose, EnvBase, TransformedEnv

from navidiff.envs.transforms import HistoryTransform, RobotCentricTransform
from navidiff.keys import AGENT_IS_STATIC, AGENT_MASK, AGENTS_RC, ROBOT_RC
from navidiff.sim.config import EnvConfig

DTYPES = {"float32": torch.float32, "float64": torch.float64}
HISTORY_KEYS = (ROBOT_RC, AGENTS_RC, AGENT_MASK, AGENT_IS_STATIC)
_ROOT_DEFAULTS = {"batch_size": 1, "device": "cpu", "dtype": "float32", "seed": None, "history": 6}


def conf_dir() -> Path:
    """The repository's Hydra tree: ``src/navidiff/../../conf``."""
    path = Path(__file__).resolve().parents[3] / "conf"
    if not (path / "config.yaml").is_file():
        raise FileNotFoundError(
            f"navidiff Hydra config not found at {path / 'config.yaml'}; navidiff's conf/ lives in "
            "the repository root, so install it editable (pip install -e .) from a checkout"
        )
    return path


def make_env_config(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Composes the root config from conf/ with CLI-style overrides, e.g. ``["env=tiny", "seed=3"]``.

    Inside a running Hydra app (GlobalHydra already initialised) the app's search path is used.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(config_name=config_name, overrides=list(overrides))
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def to_env_config(cfg: EnvConfig | DictConfig | Mapping[str, Any]) -> EnvConfig:
    """Root config, env node or `EnvConfig` -> validated `EnvConfig`."""
    if isinstance(cfg, EnvConfig):
        return cfg.validate()
    node = cfg["env"] if "env" in cfg else cfg
    if isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    return EnvConfig.from_dict(node).validate()


def _runtime(cfg: Any, name: str, value: Any) -> Any:
    """Explicit argument, else root config field, else default."""
    if value is not None:
        return value
    if isinstance(cfg, (DictConfig, Mapping)) and "env" in cfg and name in cfg:
        return cfg[name]
    return _ROOT_DEFAULTS[name]


def to_dtype(name: str | torch.dtype) -> torch.dtype:
    """``"float32"`` / ``"float64"`` (or a torch dtype) -> torch dtype; anything else raises."""
    if isinstance(name, torch.dtype) and name in DTYPES.values():
        return name
    if name not in DTYPES:
        raise ValueError(f"dtype={name!r}: unknown dtype; allowed: 'float32', 'float64'")
    return DTYPES[name]


def make_transforms(env_cfg: EnvConfig, history: int) -> Compose:
    """`RobotCentricTransform` then, if ``history > 0``, `HistoryTransform` over `HISTORY_KEYS`."""
    transforms = [RobotCentricTransform(use_heading=env_cfg.robot.kinematics == "unicycle")]
    if history > 0:
        transforms.append(HistoryTransform(history, HISTORY_KEYS))
    return Compose(*transforms)


def make_env(
    cfg: EnvConfig | DictConfig | Mapping[str, Any],
    batch_size: int | None = None,
    device: str | torch.device | None = None,
    dtype: str | torch.dtype | None = None,
    seed: int | None = None,
    transforms: bool = True,
    history: int | None = None,
    first_slot: int = 0,
) -> EnvBase:
    """Builds the batched crowd env from a config.

    Args:
        cfg: the composed root config (uses ``env``, ``batch_size``, ``device``, ``dtype``,
            ``seed``, ``history``), an env node, a plain mapping, or an `EnvConfig`.
        batch_size, device, dtype, seed, history: override the root fields (defaults without a
            root: 1, "cpu", float32, None, 6).
        transforms: wrap in a `TransformedEnv` with the robot-centric frame (``ROBOT_RC`` (B, 9),
            ``AGENTS_RC`` (B, N, 7)) and, if ``history > 0``, the window ``("hist", key)`` of shape
            (B, T, ...) for ``ROBOT_RC``, ``AGENTS_RC``, ``AGENT_MASK``, ``AGENT_IS_STATIC``.
        first_slot: env b runs the episode stream of slot ``first_slot + b`` (evaluation chunks).

    Returns:
        `CrowdNavEnv` with batch_size (B,), or its `TransformedEnv`.
    """
    from navidiff.envs.crowdnav import CrowdNavEnv

    env_cfg = to_env_config(cfg)
    b = int(_runtime(cfg, "batch_size", batch_size))
    if b < 1:
        raise ValueError(f"batch_size={b}: must be an integer >= 1")
    t = int(_runtime(cfg, "history", history))
    if t < 0:
        raise ValueError(f"history={t}: must be >= 0 (0 disables the history window)")
    env = CrowdNavEnv(
        env_cfg,
        batch_size=b,
        device=_runtime(cfg, "device", device),
        dtype=to_dtype(_runtime(cfg, "dtype", dtype)),
        seed=_runtime(cfg, "seed", seed),
        first_slot=first_slot,
    )
    if not transforms:
        return env
    return TransformedEnv(env, make_transforms(env_cfg, t))


def apply_threads(cfg: DictConfig | Mapping[str, Any]) -> None:
    """Sets torch intra-op threads from the root field ``threads`` (recipes call it once)."""
    threads = int(cfg.get("threads", 1))
    if threads < 1:
        raise ValueError(f"threads={threads}: must be an integer >= 1")
    torch.set_num_threads(threads)
