"""Config -> non-learned robot policy (`TensorDictModule`), the builders ``conf/policy/*.yaml`` target.

Each builder takes the env config (root config, ``env`` node, mapping or `EnvConfig`) and/or an
explicit ``time_step``: the control period and the robot's kinematics come from the env, never from
the policy YAML. Every policy here commands a holonomic ``(vx, vy)`` velocity and refuses a
unicycle robot at build time. ``make_policy`` dispatches on the policy node's ``name``::

    policy = make_policy(cfg.policy, cfg.env)                       # by name
    policy = hydra.utils.instantiate(cfg.policy, env_cfg=cfg.env)  # by _target_
"""
from __future__ import annotations

import inspect
from typing import Any, Callable, Mapping

from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule

from navidiff import keys
from navidiff.envs.factory import to_env_config
from navidiff.policies.linear import make_linear_policy
from navidiff.policies.orca import OrcaRobot
from navidiff.policies.social_force import SocialForceRobot
from navidiff.sim.config import EnvConfig
from navidiff.sim.orca import resolve_backend

__all__ = [
    "POLICY_BUILDERS",
    "make_orca_policy",
    "make_policy",
    "make_social_force_policy",
    "make_straight_line_policy",
]

EnvLike = EnvConfig | DictConfig | Mapping[str, Any] | None


def _time_step(builder: str, env_cfg: EnvLike, time_step: float | None) -> float:
    """Explicit ``time_step``, else the env's; checks that the robot is holonomic."""
    cfg = None
    if env_cfg is not None:
        cfg = to_env_config(env_cfg)
        if cfg.robot.kinematics != "holonomic":
            raise ValueError(
                f"env.robot.kinematics={cfg.robot.kinematics!r}: {builder} commands holonomic (vx, vy) "
                "velocities; allowed: 'holonomic'"
            )
    if time_step is None:
        if cfg is None:
            raise ValueError(f"{builder}: pass env_cfg (the env config) or time_step (the env's control period, s)")
        time_step = cfg.time_step
    if not time_step > 0:
        raise ValueError(f"{builder}: time_step={time_step!r}: must be > 0 (s)")
    return float(time_step)


def _check_bool(field: str, value: object) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{field}={value!r}: must be true or false")


def _check_name(builder: str, name: str, expected: str) -> None:
    if name != expected:
        raise ValueError(f"{builder}: name={name!r}: this builder makes policy {expected!r}")


def make_orca_policy(
    env_cfg: EnvLike = None,
    *,
    time_step: float | None = None,
    safety_space: float = 0.0,
    radius_inflation: float = 0.01,
    neighbor_dist: float = 10.0,
    max_neighbors: int = -1,
    time_horizon: float = 5.0,
    backend: str = "auto",
    use_preference: bool = False,
    name: str = "orca",
) -> TensorDictModule:
    """ORCA robot (CrowdNav's ``ORCA`` robot policy, see ``policies/orca.py``).

    ``robot_state`` (B, 9), ``agents`` (B, N, 5), ``agent_mask`` (B, N), ``agent_is_static``
    (B, N) -> ``action`` (B, 2).

    Args:
        env_cfg: env config giving ``time_step`` and the robot's kinematics.
        time_step: s, overrides the env's control period.
        safety_space: m, added to every ORCA radius (CrowdNav's robot ORCA: 0).
        radius_inflation: m, CrowdNav's ``+ 0.01`` on every ORCA radius.
        neighbor_dist: m, ORCA neighbour distance.
        max_neighbors: nearest neighbours considered, ``-1`` all (CrowdNav: 10).
        time_horizon: s, ORCA time horizon.
        backend: ORCA implementation: ``torch`` | ``numba`` | ``auto`` (numba on CPU where it imports).
        use_preference: read ``preference`` (B, 3): the social distance sets the ORCA margin, the speed
            fraction the max speed (the passing side has no meaning for ORCA).
        name: must be ``"orca"`` (the YAML's dispatch field).
    """
    _check_name("make_orca_policy", name, "orca")
    if not neighbor_dist > 0 or not time_horizon > 0:
        raise ValueError(
            f"policy: neighbor_dist={neighbor_dist!r}, time_horizon={time_horizon!r}: both must be > 0"
        )
    if safety_space < 0 or radius_inflation < 0:
        raise ValueError(
            f"policy: safety_space={safety_space!r}, radius_inflation={radius_inflation!r}: both must be >= 0 (m)"
        )
    if int(max_neighbors) != max_neighbors or (max_neighbors < 0 and max_neighbors != -1):
        raise ValueError(f"policy.max_neighbors={max_neighbors!r}: expected -1 (all) or an integer >= 0")
    resolve_backend(backend, "cpu", field="policy.backend")  # unknown names fail here, at start-up
    module = OrcaRobot(
        _time_step("make_orca_policy", env_cfg, time_step),
        safety_space=safety_space,
        radius_inflation=radius_inflation,
        neighbor_dist=neighbor_dist,
        max_neighbors=int(max_neighbors),
        time_horizon=time_horizon,
        backend=backend,
    )
    _check_bool("policy.use_preference", use_preference)
    in_keys = [keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC]
    return TensorDictModule(module, in_keys=in_keys + ([keys.PREFERENCE] if use_preference else []),
                            out_keys=[keys.ACTION])


def make_social_force_policy(
    env_cfg: EnvLike = None,
    *,
    time_step: float | None = None,
    A: float = 2.0,
    B: float = 1.0,
    KI: float = 1.0,
    use_preference: bool = False,
    name: str = "social_force",
) -> TensorDictModule:
    """Social-force robot (DSRNN's ``SOCIAL_FORCE``, see ``policies/social_force.py``).

    ``robot_state`` (B, 9), ``agents`` (B, N, 5), ``agent_mask`` (B, N) -> ``action`` (B, 2).

    Args:
        env_cfg: env config giving ``time_step`` and the robot's kinematics.
        time_step: s, overrides the env's control period.
        A: interaction strength (DSRNN: 2).
        B: m, interaction range (DSRNN: 1).
        KI: relaxation gain towards the preferred velocity (DSRNN: 1).
        use_preference: read ``preference`` (B, 3): the speed fraction scales the desired speed and cap
            (distance and side have no meaning for social force).
        name: must be ``"social_force"``.
    """
    _check_name("make_social_force_policy", name, "social_force")
    if not B > 0:
        raise ValueError(f"policy.B={B!r}: the interaction range must be > 0 (m)")
    module = SocialForceRobot(_time_step("make_social_force_policy", env_cfg, time_step), A=A, B=B, KI=KI)
    _check_bool("policy.use_preference", use_preference)
    in_keys = [keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK] + ([keys.PREFERENCE] if use_preference else [])
    return TensorDictModule(module, in_keys=in_keys, out_keys=[keys.ACTION])


def make_straight_line_policy(
    env_cfg: EnvLike = None, *, time_step: float | None = None, name: str = "linear"
) -> TensorDictModule:
    """Straight line to the goal at ``v_pref`` (``policies/linear.py``).

    ``robot_state`` (B, 9) -> ``action`` (B, 2).

    Args:
        env_cfg: env config giving ``time_step`` and the robot's kinematics.
        time_step: s, overrides the env's control period.
        name: must be ``"linear"``.
    """
    _check_name("make_straight_line_policy", name, "linear")
    return make_linear_policy(_time_step("make_straight_line_policy", env_cfg, time_step))


POLICY_BUILDERS: dict[str, Callable[..., TensorDictModule]] = {
    "orca": make_orca_policy,
    "social_force": make_social_force_policy,
    "linear": make_straight_line_policy,
}


def make_policy(
    cfg_policy: DictConfig | Mapping[str, Any], env_cfg: EnvLike = None, **overrides: Any
) -> TensorDictModule:
    """Builds the policy named by ``cfg_policy.name`` with the node's other fields.

    Args:
        cfg_policy: a ``conf/policy/*.yaml`` node (``_target_`` is ignored here).
        env_cfg: env config (root, ``env`` node, mapping or `EnvConfig`).
        **overrides: extra builder arguments, e.g. ``time_step``.

    Returns:
        the policy `TensorDictModule` writing ``action`` (B, 2).
    """
    node = OmegaConf.to_container(cfg_policy, resolve=True) if isinstance(cfg_policy, DictConfig) else dict(cfg_policy)
    name = node.get("name")
    if name not in POLICY_BUILDERS:
        raise ValueError(f"policy.name={name!r}: unknown policy; allowed: {sorted(POLICY_BUILDERS)}")
    builder = POLICY_BUILDERS[name]
    fields = {k: v for k, v in node.items() if not k.startswith("_")}
    fields.update(overrides)
    allowed = set(inspect.signature(builder).parameters) - {"env_cfg"}
    unknown = sorted(set(fields) - allowed)
    if unknown:
        raise ValueError(f"policy ({name}): unknown field(s) {unknown}; allowed: {sorted(allowed)}")
    return builder(env_cfg, **fields)
