"""Config -> encoders, actor and critic; the builders ``conf/model/*/*.yaml`` target.

``model_cfg`` is the composed ``cfg.model`` node with sub-nodes ``encoder`` (star | mlp), ``actor``
(gaussian) and ``critic`` (value). Each YAML's ``_target_`` is a builder below that takes the YAML
fields plus runtime sizes/objects as keyword arguments::

    actor = make_actor(cfg.model, env)    # ProbabilisticActor: obs -> action, action_log_prob
    critic = make_critic(cfg.model, env)  # ValueOperator: obs -> state_value (its own encoder)

Sizes (agents N, feature widths, history T, action box) are read from the env's specs, never from
YAML. See docs/models.md.
"""
from __future__ import annotations

import inspect
from typing import Any, Mapping, Sequence

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import InteractionType, TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.modules import ProbabilisticActor, ValueOperator

from navidiff import keys
from navidiff.models.encoder import MLPEncoder, SpatialTemporalEncoder
from navidiff.models.heads import ACTIVATIONS, BoxTanhNormal, GaussianHead, ValueNet

__all__ = [
    "build",
    "encoder_in_keys",
    "make_actor",
    "make_critic",
    "make_encoder",
    "make_gaussian_actor",
    "make_mlp_encoder",
    "make_star_encoder",
    "make_value_critic",
    "observation_sizes",
]

_OBS = (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC)


def encoder_in_keys(history: int) -> list[NestedKey]:
    """Encoder inputs: ``("hist", k)`` for k in robot_rc, agents_rc, agent_mask, agent_is_static, or the flat keys."""
    return [(keys.HIST, k) for k in _OBS] if history > 0 else list(_OBS)


def observation_sizes(env: Any) -> dict[str, int]:
    """``n_agents``, ``robot_dim``, ``agent_dim``, ``history`` from an env (or its observation spec)."""
    spec: Composite = env.observation_spec if hasattr(env, "observation_spec") else env
    history = spec[keys.HIST, keys.ROBOT_RC].shape[-2] if keys.HIST in spec.keys() else 0
    if history == 0 and keys.ROBOT_RC not in spec.keys():
        raise KeyError(f"observation spec has no {keys.ROBOT_RC!r}: build the env with make_env(cfg) (transforms=True)")
    robot, agents = (spec[k] for k in encoder_in_keys(history)[:2])
    return {
        "n_agents": agents.shape[-2], "robot_dim": robot.shape[-1], "agent_dim": agents.shape[-1], "history": history
    }


def build(node: DictConfig | Mapping[str, Any], **runtime: Any) -> Any:
    """Calls ``node._target_`` with the node's fields plus ``runtime`` keyword arguments.

    Like ``hydra.utils.instantiate``, but runtime objects (modules, specs) are passed as they are
    (Hydra would merge them into the config, which fails for specs), and an unknown YAML field
    fails naming the field and the builder's allowed fields.
    """
    fields = OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)
    target = fields.pop("_target_", None)
    if target is None:
        raise ValueError(f"model config node {sorted(fields)} has no _target_ (the builder to call)")
    fields = {k: v for k, v in fields.items() if not k.startswith("_")}
    fn = hydra.utils.get_method(target)
    allowed = set(inspect.signature(fn).parameters) - set(runtime)
    unknown = sorted(set(fields) - allowed)
    if unknown:
        raise ValueError(f"{target}: unknown config field(s) {unknown}; allowed: {sorted(allowed)}")
    return fn(**fields, **runtime)


def _check_ints(builder: str, **fields: int) -> None:
    for name, value in fields.items():
        if int(value) != value or value < 1:
            raise ValueError(f"{builder}: {name}={value!r}: must be an integer >= 1")


def make_star_encoder(
    *,
    n_agents: int,
    robot_dim: int,
    agent_dim: int,
    history: int,
    d_model: int = 64,
    heads: int = 4,
    ffn: int = 256,
    spatial_layers: int = 2,
    temporal_layers: int = 1,
    fusion_layers: int = 1,
    stacked: bool = False,
) -> SpatialTemporalEncoder:
    """`SpatialTemporalEncoder` (``model/encoder=star``); ``history`` 0 is read as one frame."""
    _check_ints("encoder(star)", d_model=d_model, heads=heads, ffn=ffn, spatial_layers=spatial_layers,
                temporal_layers=temporal_layers, fusion_layers=fusion_layers)
    return SpatialTemporalEncoder(n_agents, robot_dim, agent_dim, history, d_model, heads, ffn,
                                  spatial_layers, temporal_layers, fusion_layers, stacked)


def make_mlp_encoder(
    *, n_agents: int, robot_dim: int, agent_dim: int, history: int, d_model: int = 64, hidden: int = 128
) -> MLPEncoder:
    """`MLPEncoder` (``model/encoder=mlp``) on the last frame."""
    _check_ints("encoder(mlp)", d_model=d_model, hidden=hidden)
    return MLPEncoder(n_agents, robot_dim, agent_dim, history, d_model, hidden)


def make_encoder(
    cfg_encoder: DictConfig | Mapping[str, Any], n_agents: int, robot_dim: int, agent_dim: int, history: int
) -> nn.Module:
    """Instantiates ``cfg_encoder._target_`` with the runtime sizes; returns the encoder `nn.Module`.

    The module maps ``(robot, agents, mask, is_static)`` -> ``(agent_feat (*b, N+1, d), robot_feat (*b, d))``
    and has a ``d_model`` attribute.
    """
    return build(cfg_encoder, n_agents=n_agents, robot_dim=robot_dim, agent_dim=agent_dim, history=history)


def _box(action_spec: TensorSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """(A,) low and high of an unbatched or batched `Bounded` spec."""
    if not isinstance(action_spec, Bounded):
        raise TypeError(f"actor: the action spec must be Bounded (a box), got {type(action_spec).__name__}")
    a = action_spec.shape[-1]
    return action_spec.space.low.reshape(-1, a)[0].clone(), action_spec.space.high.reshape(-1, a)[0].clone()


def make_gaussian_actor(
    *,
    encoder: nn.Module,
    history: int,
    action_spec: TensorSpec,
    hidden: Sequence[int] = (256, 256),
    activation: str = "tanh",
    state_dependent_scale: bool = True,
    init_scale: float = 1.0,
    min_scale: float = 0.01,
    loc_bound: float = 3.0,
    default_interaction_type: str = "deterministic",
) -> ProbabilisticActor:
    """TanhNormal policy in the action box (``model/actor=gaussian``).

    Chain: encoder obs -> ``agent_feat`` (*b, N+1, d), ``robot_feat`` (*b, d); `GaussianHead`
    ``robot_feat`` -> ``loc``, ``scale`` (*b, A); `BoxTanhNormal` in ``[low, high]`` of
    ``action_spec`` -> ``action`` (*b, A) and ``action_log_prob`` (*b,) (``return_log_prob=True``).

    Args:
        encoder: encoder module (see `make_encoder`); history: T of its inputs (0 = flat keys).
        action_spec: the env's `Bounded` action spec (batched or not).
        hidden, activation: MLP of the head. state_dependent_scale: scale from the MLP, else a
            learned (A,) parameter. init_scale, min_scale: pre-tanh std at init and its floor.
        loc_bound: bound of the pre-tanh location. default_interaction_type: value outside any
            ``set_exploration_type`` block (``deterministic`` = ``mode`` = the squashed median;
            collectors set ``random``).
    """
    if str(default_interaction_type).lower() not in {t.value for t in InteractionType}:
        raise ValueError(f"actor.default_interaction_type={default_interaction_type!r}: allowed: "
                         f"{sorted(t.value for t in InteractionType)}")
    if activation not in ACTIVATIONS:
        raise ValueError(f"actor.activation={activation!r}: allowed: {sorted(ACTIVATIONS)}")
    low, high = _box(action_spec)
    enc = TensorDictModule(encoder, in_keys=encoder_in_keys(history), out_keys=[keys.AGENT_FEAT, keys.ROBOT_FEAT])
    head = GaussianHead(encoder.d_model, low.numel(), tuple(hidden), activation, state_dependent_scale,
                        init_scale, min_scale, loc_bound)
    params = TensorDictModule(head, in_keys=[keys.ROBOT_FEAT], out_keys=[keys.LOC, keys.SCALE])
    return ProbabilisticActor(
        TensorDictSequential(enc, params),
        in_keys=[keys.LOC, keys.SCALE],
        out_keys=[keys.ACTION],
        spec=Bounded(low=low, high=high, shape=low.shape, dtype=low.dtype, device=low.device),
        distribution_class=BoxTanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
        default_interaction_type=InteractionType(str(default_interaction_type).lower()),
    )


def make_value_critic(
    *, encoder: nn.Module, history: int, hidden: Sequence[int] = (256, 256), activation: str = "tanh"
) -> ValueOperator:
    """State-value critic (``model/critic=value``): obs -> ``state_value`` (*b, 1) via its own encoder."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"critic.activation={activation!r}: allowed: {sorted(ACTIVATIONS)}")
    net = ValueNet(encoder, encoder.d_model, tuple(hidden), activation)
    return ValueOperator(net, in_keys=encoder_in_keys(history), out_keys=[keys.STATE_VALUE])


def _action_spec(env: Any) -> TensorSpec:
    spec = getattr(env, "action_spec_unbatched", None)
    return spec if spec is not None else env.action_spec


def _place(module: nn.Module, env: Any, history: int) -> Any:
    """Moves ``module`` to the device and float dtype of the env's robot observation."""
    spec = env.observation_spec if hasattr(env, "observation_spec") else env
    robot = spec[encoder_in_keys(history)[0]]
    return module.to(robot.device).to(robot.dtype)


def make_actor(model_cfg: DictConfig, env: Any) -> ProbabilisticActor:
    """``model_cfg.encoder`` + ``model_cfg.actor`` on ``env``'s specs -> the policy (see `make_gaussian_actor`).

    The modules are moved to the device and float dtype of the env's observations.
    """
    sizes = observation_sizes(env)
    encoder = make_encoder(model_cfg.encoder, **sizes)
    actor = build(model_cfg.actor, encoder=encoder, history=sizes["history"], action_spec=_action_spec(env))
    return _place(actor, env, sizes["history"])


def make_critic(model_cfg: DictConfig, env: Any) -> ValueOperator:
    """``model_cfg.encoder`` (a fresh instance) + ``model_cfg.critic`` on ``env``'s specs -> the critic."""
    sizes = observation_sizes(env)
    encoder = make_encoder(model_cfg.encoder, **sizes)
    critic = build(model_cfg.critic, encoder=encoder, history=sizes["history"])
    return _place(critic, env, sizes["history"])
