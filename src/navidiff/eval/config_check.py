"""Start-up checks of the ``eval`` node: every bad value named as ``eval.<field>=<value>: <what is allowed>``.

The entry points (recipes/evaluate.py, recipes/navigate.py, `navidiff.train.pipeline.run_training`)
call `check_eval_config` before anything runs, so that ``eval.episodes=0`` fails naming
``eval.episodes`` at start-up, not ``batch_size`` after a training, and each human count of
``eval.humans`` is checked against the env's geometry under its own name.
"""
from __future__ import annotations

import math
from typing import Any

from omegaconf import DictConfig, OmegaConf

from navidiff.eval.preferences import PREFERENCE_MODES, grid_points
from navidiff.sim.config import EnvConfig
from navidiff.sim.validate import check_preference

__all__ = ["EVAL_SPEED_CAPS", "check_eval_config"]

EVAL_SPEED_CAPS = ("none", "deploy")  # eval.speed_cap: rebuild a saved DeployPolicy without / with the speed cap
EVAL_SELECTS = ("none", "preference")  # eval.select: rebuild a saved DeployPolicy without / with the preference selection


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_eval_config(cfg: DictConfig, settings: bool = True) -> None:
    """Raises one ValueError listing every bad ``cfg.eval`` field (and human count that the env cannot hold).

    ``settings=False`` skips the check of each ``eval.humans`` count against the env's geometry (a
    training without final evaluation uses ``eval.*`` for its validation metrics only).
    """
    ev = OmegaConf.to_container(cfg.eval, resolve=True)
    errors: list[str] = []

    def fail(field: str, value: Any, rule: str) -> None:
        errors.append(f"eval.{field}={value!r}: {rule}")

    if not (_is_int(ev.get("episodes")) and ev["episodes"] >= 1):
        fail("episodes", ev.get("episodes"), "must be an integer >= 1 (test episodes per setting)")
    bs = ev.get("batch_size")
    if bs is not None and not (_is_int(bs) and bs >= 1):
        fail("batch_size", bs, "must be null (all episodes in one batch) or an integer >= 1")
    humans = ev.get("humans")
    if humans is not None:
        if not isinstance(humans, list) or not humans or not all(_is_int(h) and h >= 0 for h in humans):
            fail("humans", humans, "must be null (the env's num_humans) or a non-empty list of integers >= 0")
        elif settings:
            env = OmegaConf.to_container(cfg.env, resolve=True)
            EnvConfig.from_dict(env).validate()  # a bad env field is its own error, not one of eval.humans
            for h in humans:
                try:
                    EnvConfig.from_dict({**env, "num_humans": h}).validate()
                except ValueError as err:
                    fail("humans", humans, f"{h} humans do not fit this env: {str(err).splitlines()[0]}")
    dist = ev.get("discomfort_dist")
    if not isinstance(dist, (int, float)) or isinstance(dist, bool) or not (math.isfinite(dist) and dist >= 0):
        fail("discomfort_dist", dist, "must be a finite number >= 0 (m)")
    gamma = ev.get("gamma")
    if not isinstance(gamma, (int, float)) or isinstance(gamma, bool) or not 0.0 < gamma <= 1.0:
        fail("gamma", gamma, "must be a number in (0, 1]")
    if not (_is_int(ev.get("bootstrap")) and ev["bootstrap"] >= 1):
        fail("bootstrap", ev.get("bootstrap"), "must be an integer >= 1 (resamples of each interval)")
    if not _is_int(ev.get("bootstrap_seed")):
        fail("bootstrap_seed", ev.get("bootstrap_seed"), "must be an integer")
    render = ev.get("render_episodes")
    if render is not None and not (isinstance(render, list) and all(_is_int(i) and i >= 0 for i in render)):
        fail("render_episodes", render, "must be a list of episode indices >= 0 ([] for none)")
    for flag in ("gif", "allow_config_mismatch"):
        if flag in ev and not isinstance(ev[flag], bool):
            fail(flag, ev[flag], "must be true or false")
    if ev.get("test_preference") is not None:
        try:
            check_preference(ev["test_preference"], "eval.test_preference")
        except ValueError as err:
            errors.append(str(err))
    cap = ev.get("speed_cap")
    if cap is not None and cap not in EVAL_SPEED_CAPS:
        fail("speed_cap", cap, f"allowed: null (as saved), {', '.join(EVAL_SPEED_CAPS)}")
    sel = ev.get("select")
    if sel is not None and sel not in EVAL_SELECTS:
        fail("select", sel, f"allowed: null (as saved), {', '.join(EVAL_SELECTS)}")
    elif sel is not None and not cfg.get("checkpoint"):
        fail("select", sel, "rebuilds a saved policy: it needs checkpoint=... (a run's policy.pt); a policy=... robot "
                            "or a training takes the top-level select node instead")
    mode = ev.get("preferences", "default")
    if mode not in PREFERENCE_MODES:
        fail("preferences", mode, f"allowed: {', '.join(PREFERENCE_MODES)}")
    elif mode == "grid":
        try:
            grid_points(ev.get("preference_grid") or {})
        except ValueError as err:
            errors.append(str(err))
    if errors:
        raise ValueError("\n".join(errors))
