"""Config -> encoders, actor and critic; the builders ``conf/model/*/*.yaml`` target.

``model_cfg`` is the composed ``cfg.model`` node with sub-nodes ``encoder`` (star | mlp), ``ph``
(none | port_hamiltonian), ``actor`` (gaussian | diffusion) and ``critic`` (value). Each YAML's ``_target_`` is a builder below that takes the YAML
fields plus runtime sizes/objects as keyword arguments::

    actor = make_actor(cfg.model, env)    # ProbabilisticActor: obs -> action, action_log_prob
    critic = make_critic(cfg.model, env, actor)  # obs -> state_value (own encoder, or the actor's: share_encoder)

Sizes (agents N, feature widths, history T, action box) are read from the env's specs, never from
YAML. See docs/models.md.
"""
from __future__ import annotations

import inspect
from typing import Any, Mapping, Sequence

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import InteractionType, TensorDictModule, TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded, Composite, TensorSpec
from torchrl.modules import ProbabilisticActor, ValueOperator

from navidiff import keys
from navidiff.models.encoder import MLPEncoder, SpatialTemporalEncoder
from navidiff.models.heads import ACTIVATIONS, BoxTanhNormal, ConcatMLP, GaussianHead, RobotFeatures, ValueNet
from navidiff.models.port_hamiltonian import PortHamiltonianLayer
from navidiff.models.condition import PREFERENCE_DIM, ConditionEncoder
from navidiff.models.diffusion import LeapfrogHead
from navidiff.models.mirror import SideMirror, check_canonical_side, find_mirror, reflect_action
from navidiff.models.mixture import UniformTanhMixture
from navidiff.models.stages import AnchoredGaussianHead, LeapfrogStage, PortHamiltonianStage, ScaleHead

__all__ = [
    "SHARED_CRITIC",
    "actor_encoder",
    "build",
    "encoder_in_keys",
    "make_actor",
    "make_critic",
    "make_diffusion_actor",
    "make_eps_aux_loss",
    "make_encoder",
    "make_gaussian_actor",
    "make_mlp_encoder",
    "make_no_ph",
    "make_port_hamiltonian",
    "make_star_encoder",
    "make_value_critic",
    "observation_sizes",
    "value_head",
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
    fast: bool = True,
) -> SpatialTemporalEncoder:
    """`SpatialTemporalEncoder` (``model/encoder=star``); ``history`` 0 is read as one frame."""
    _check_ints("encoder(star)", d_model=d_model, heads=heads, ffn=ffn, spatial_layers=spatial_layers,
                temporal_layers=temporal_layers, fusion_layers=fusion_layers)
    return SpatialTemporalEncoder(n_agents, robot_dim, agent_dim, history, d_model, heads, ffn,
                                  spatial_layers, temporal_layers, fusion_layers, stacked, fast)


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
    max_scale: float | None = None,
    default_interaction_type: str = "deterministic",
    ph: TensorDictModule | None = None,
    side_mirror: bool = False,
    canonical_side: int = 1,
) -> ProbabilisticActor:
    """TanhNormal policy in the action box (``model/actor=gaussian``).

    Chain: encoder obs -> ``robot_feat`` (*b, d) (and ``agent_feat`` (*b, N+1, d) with a PH stage); `GaussianHead`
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
        ph: the port-Hamiltonian stage (`make_port_hamiltonian`) or None; with it the chain is
            encoder -> PH -> `AnchoredGaussianHead` (``robot_feat``, ``ph_action`` -> ``loc``, ``scale``).
        side_mirror: the stages run in the frame where a side -1 request reads as +1 (`SideMirror`);
            ``canonical_side`` -1: where a side +1 request reads as +1 instead.
    """
    interaction = _interaction(default_interaction_type)
    if activation not in ACTIVATIONS:
        raise ValueError(f"actor.activation={activation!r}: allowed: {sorted(ACTIVATIONS)}")
    low, high = _box(action_spec)
    enc = _encoder_stage(encoder, encoder_in_keys(history), agents=ph is not None)
    head_args = (encoder.d_model, low.numel(), tuple(hidden), activation, state_dependent_scale, init_scale,
                 min_scale, loc_bound, max_scale)
    if ph is None:
        stages = [enc, TensorDictModule(GaussianHead(*head_args), in_keys=[keys.ROBOT_FEAT], out_keys=[keys.LOC, keys.SCALE])]
    else:
        head = AnchoredGaussianHead(low, high, *head_args)
        stages = [enc, ph, TensorDictModule(head, in_keys=[keys.ROBOT_FEAT, keys.PH_ACTION], out_keys=[keys.LOC, keys.SCALE])]
    return ProbabilisticActor(
        _side_frame(TensorDictSequential(*stages), side_mirror, canonical_side),
        in_keys=[keys.LOC, keys.SCALE],
        out_keys=[keys.ACTION],
        spec=Bounded(low=low, high=high, shape=low.shape, dtype=low.dtype, device=low.device),
        distribution_class=BoxTanhNormal,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
        default_interaction_type=interaction,
    )


def _encoder_stage(encoder: nn.Module, obs: list[NestedKey], agents: bool) -> TensorDictModule:
    """The actor's encoder stage: ``agent_feat`` and ``robot_feat`` when a later stage reads every agent's row
    (the PH layer), else ``robot_feat`` alone (`RobotFeatures`: the encoder's cheaper robot-only path)."""
    if agents:
        return TensorDictModule(encoder, in_keys=obs, out_keys=[keys.AGENT_FEAT, keys.ROBOT_FEAT])
    return TensorDictModule(RobotFeatures(encoder), in_keys=obs, out_keys=[keys.ROBOT_FEAT])


def _side_frame(stages: TensorDictSequential, side_mirror: bool, canonical_side: int = 1) -> TensorDictModuleBase:
    """``stages``, wrapped in `SideMirror` (its ``canonical_side``) when ``side_mirror`` (checked: true or false)."""
    if not isinstance(side_mirror, bool):
        raise ValueError(f"actor.side_mirror={side_mirror!r}: must be true or false")
    side = check_canonical_side(canonical_side)
    if side != 1.0 and not side_mirror:
        raise ValueError(f"actor.canonical_side={canonical_side!r} needs actor.side_mirror=true (without the mirror "
                         "no request is reflected)")
    return SideMirror(stages, side) if side_mirror else stages


def _interaction(value: str) -> InteractionType:
    if str(value).lower() not in {t.value for t in InteractionType}:
        raise ValueError(f"actor.default_interaction_type={value!r}: allowed: "
                         f"{sorted(t.value for t in InteractionType)}")
    return InteractionType(str(value).lower())


def make_diffusion_actor(
    *,
    encoder: nn.Module,
    history: int,
    action_spec: TensorSpec,
    agent_dim: int,
    ph: TensorDictModule | None = None,
    candidates: int = 20,
    steps: int = 100,
    beta_start: float = 1e-4,
    beta_end: float = 5e-2,
    leap: int = 5,
    hidden: int = 256,
    time_embed: int = 16,
    noise_scale: float = 0.0,
    cond_width: int = 16,
    scale_hidden: Sequence[int] = (64,),
    init_scale: float = 0.5,
    min_scale: float = 0.01,
    max_scale: float | None = None,
    eps_loss_coeff: float = 1.0,
    default_interaction_type: str = "deterministic",
    init_reads_cond: bool = False,
    side_mirror: bool = False,
    pref_norm: bool = False,
    canonical_side: int = 1,
) -> ProbabilisticActor:
    """Leapfrog diffusion actor (``model/actor=diffusion``; NaviSTAR+Diff, and NaviDIFF with ``ph``).

    Chain: encoder -> ``robot_feat`` (and ``agent_feat`` with a PH stage); `ConditionEncoder` (``preference``, agents of
    the newest frame) -> ``cond`` = I_C; [PH stage -> ``ph_action`` ...]; `LeapfrogStage` ->
    ``cand_actions`` (*b, K, 2), ``led_mu``, ``led_logvar``; `ScaleHead` -> ``scale`` (*b, 2);
    `UniformTanhMixture` over the K candidates in the action box -> ``action``, ``action_log_prob``.
    The deterministic action is the medoid candidate. ``init_reads_cond``: the LED initializer
    (mu, log-variance, C) reads I_C as well as ``robot_feat`` (the denoiser always does). ``side_mirror``: the
    stages run in the frame where a side -1 request reads as +1 (`SideMirror`; ``canonical_side`` -1: a side +1
    request). ``pref_norm``: I_C carries the
    preference centred and scaled (`ConditionEncoder`'s ``normalize``).
    """
    interaction = _interaction(default_interaction_type)
    if not isinstance(init_reads_cond, bool):
        raise ValueError(f"actor.init_reads_cond={init_reads_cond!r}: must be true or false")
    low, high = _box(action_spec)
    obs = encoder_in_keys(history)
    enc = _encoder_stage(encoder, obs, agents=ph is not None)
    cond_net = ConditionEncoder(agent_dim, history, width=cond_width, normalize=pref_norm)
    cond = TensorDictModule(cond_net, in_keys=[keys.PREFERENCE, *obs[1:]], out_keys=[keys.COND])
    head = LeapfrogHead(encoder.d_model, cond_net.out_dim, low.numel(), candidates, steps, beta_start, beta_end,
                        leap, hidden, time_embed, noise_scale, anchored=ph is not None, init_cond=init_reads_cond)
    led_in = [keys.ROBOT_FEAT, keys.COND] + ([keys.PH_ACTION] if ph is not None else [])
    led = TensorDictModule(LeapfrogStage(head, low, high, eps_loss_coeff), in_keys=led_in,
                           out_keys=[keys.CAND_ACTIONS, keys.LED_MU, keys.LED_LOGVAR])
    scale = TensorDictModule(ScaleHead(encoder.d_model, low.numel(), tuple(scale_hidden), init_scale, min_scale, max_scale),
                             in_keys=[keys.ROBOT_FEAT], out_keys=[keys.SCALE])
    stages = [enc, cond] + ([ph] if ph is not None else []) + [led, scale]
    return ProbabilisticActor(
        _side_frame(TensorDictSequential(*stages), side_mirror, canonical_side),
        in_keys={"loc": keys.CAND_ACTIONS, "scale": keys.SCALE},
        out_keys=[keys.ACTION],
        spec=Bounded(low=low, high=high, shape=low.shape, dtype=low.dtype, device=low.device),
        distribution_class=UniformTanhMixture,
        distribution_kwargs={"low": low, "high": high},
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
        default_interaction_type=interaction,
    )


def make_eps_aux_loss(actor: nn.Module) -> Any:
    """``td -> scalar`` auxiliary loss of a diffusion actor (None for other actors, or coefficient 0).

    Recomputes ``robot_feat`` and ``cond`` of the minibatch without gradient (the auxiliary loss
    trains the denoiser only; the RL loss trains everything end to end) and returns
    `LeapfrogStage.aux_loss` on the stored ``action``.
    """
    stage = next((m for m in actor.modules() if isinstance(m, LeapfrogStage)), None)
    if stage is None or stage.eps_loss_coeff == 0:
        return None
    wanted = {keys.ROBOT_FEAT, keys.COND}
    feats = [m for m in actor.modules() if isinstance(m, TensorDictModule) and not isinstance(m, TensorDictSequential)
             and wanted & set(m.out_keys)]
    features = TensorDictSequential(*feats)
    mirror = find_mirror(actor)

    def aux(td: Any) -> torch.Tensor:
        action = td.get(keys.ACTION)
        with torch.no_grad():
            if mirror is None:
                out = features(td.select(*features.in_keys, strict=False).clone(False))
            else:  # the denoiser works in the canonical frame: reflected inputs and action
                out, sign = mirror.canonical(td)
                out = features(out)
                action = reflect_action(action, sign)
        return stage.aux_loss(action, out.get(keys.ROBOT_FEAT), out.get(keys.COND))

    return aux


def make_no_ph(**_runtime: Any) -> None:
    """``model/ph=none``: no port-Hamiltonian stage (the identity: nothing is inserted)."""
    return None


def make_port_hamiltonian(
    *,
    feat_dim: int,
    history: int,
    time_step: float,
    kinematics: str,
    hidden: int = 64,
    barrier_length: float = 0.3,
    force_scale: float = 10.0,
    r0: float = 0.0,
    debug: bool = False,
    fast: bool = True,
    side_force: float = 0.0,
    side_length: float = 0.3,
    side_radius: float = 3.0,
) -> TensorDictModule:
    """`PortHamiltonianStage` as a TensorDictModule (``model/ph=port_hamiltonian``).

    in_keys: the robot-centric observation (newest frame of the window), ``agent_feat``, ``preference``;
    out_keys: ``ph_action``, ``ph_force``, ``ph_energy`` (+ ``ph_R``, ``ph_J``, ``ph_grad_H`` when ``debug``).
    ``time_step`` (the env's) is the zero-order hold T of ``a = v + T u``; the layer needs a holonomic robot.
    """
    if kinematics != "holonomic":
        raise ValueError(f"model.ph=port_hamiltonian needs env.robot.kinematics='holonomic' (its command is a "
                         f"velocity v + T u), got {kinematics!r}; use model/ph=none for unicycle robots")
    layer = PortHamiltonianLayer(feat_dim, hidden, time_step, barrier_length, force_scale, r0, debug, fast,
                                 side_force, side_length, side_radius)
    obs = encoder_in_keys(history)
    out = [keys.PH_ACTION, keys.PH_FORCE, keys.PH_ENERGY] + ([keys.PH_R, keys.PH_J, keys.PH_GRAD_H] if debug else [])
    return TensorDictModule(PortHamiltonianStage(layer, history), in_keys=[*obs, keys.AGENT_FEAT, keys.PREFERENCE],
                            out_keys=out)


def make_value_critic(
    *,
    encoder: nn.Module,
    history: int,
    hidden: Sequence[int] = (256, 256),
    activation: str = "tanh",
    share_encoder: bool = False,
    reads_preference: bool = False,
) -> TensorDictModule:
    """State-value critic (``model/critic=value``): obs [, ``preference`` (*b, 3)] -> ``state_value`` (*b, 1).

    ``reads_preference``: the value MLP reads ``[robot_feat, preference]``, so V can tell how well the
    state suits the episode's I_C (whose terms the preference reward scores); else ``robot_feat`` only.

    ``share_encoder: false``: a `ValueOperator` with its own encoder (``encoder`` is a fresh instance).
    ``share_encoder: true``: ``encoder`` is the actor's; the critic is the chain encoder -> ``robot_feat``
    -> value MLP (`SHARED_CRITIC`), whose last module, the value head on ``robot_feat``, is what the PPO
    loss runs after the actor has written ``robot_feat`` (one encoder pass per minibatch, `value_head`).
    """
    if activation not in ACTIVATIONS:
        raise ValueError(f"critic.activation={activation!r}: allowed: {sorted(ACTIVATIONS)}")
    for name, flag in (("share_encoder", share_encoder), ("reads_preference", reads_preference)):
        if not isinstance(flag, bool):
            raise ValueError(f"critic.{name}={flag!r}: must be true or false")
    extra = PREFERENCE_DIM if reads_preference else 0
    net = ValueNet(encoder, encoder.d_model, tuple(hidden), activation, extra_dim=extra)
    pref = [keys.PREFERENCE] if reads_preference else []
    if not share_encoder:
        return ValueOperator(net, in_keys=[*encoder_in_keys(history), *pref], out_keys=[keys.STATE_VALUE])
    value_mlp = ConcatMLP(net.mlp) if reads_preference else net.mlp  # the bare MLP keeps older checkpoints' keys
    head = ValueOperator(value_mlp, in_keys=[keys.ROBOT_FEAT, *pref], out_keys=[keys.STATE_VALUE])
    chain = TensorDictSequential(_encoder_stage(encoder, encoder_in_keys(history), agents=False), head)
    chain.__dict__[SHARED_CRITIC] = True
    return chain


SHARED_CRITIC = "navidiff_shared_encoder"  # attribute marking a critic built with share_encoder: true


def value_head(critic: TensorDictModule) -> TensorDictModule | None:
    """The value head (``robot_feat`` -> ``state_value``) of a critic that shares the actor's encoder, else None."""
    return critic[-1] if critic.__dict__.get(SHARED_CRITIC, False) else None


def actor_encoder(actor: nn.Module) -> nn.Module:
    """The crowd encoder of an actor: the module of its stage that writes ``robot_feat`` (unwrapped from
    `RobotFeatures`); any encoder class (star, mlp, the baselines')."""
    stages = [m for m in actor.modules() if isinstance(m, TensorDictModule) and not isinstance(m, TensorDictSequential)
              and keys.ROBOT_FEAT in m.out_keys]
    if len(stages) != 1:
        raise ValueError(f"model.critic.share_encoder=true needs an actor with one stage writing {keys.ROBOT_FEAT!r}, "
                         f"found {len(stages)}")
    module = stages[0].module
    return module.encoder if isinstance(module, RobotFeatures) else module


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
    env_cfg = _env_cfg(env)
    ph_node = model_cfg.get("ph") or {"_target_": f"{__name__}.make_no_ph"}
    ph = build(ph_node, **_accepted(ph_node, feat_dim=encoder.d_model, history=sizes["history"],
                                    time_step=env_cfg.time_step, kinematics=env_cfg.robot.kinematics))
    runtime = {"encoder": encoder, "history": sizes["history"], "action_spec": _action_spec(env), "ph": ph,
               "agent_dim": sizes["agent_dim"]}
    actor = build(model_cfg.actor, **_accepted(model_cfg.actor, **runtime))
    return _place(actor, env, sizes["history"])


def _accepted(node: Any, **runtime: Any) -> dict[str, Any]:
    """The runtime keyword arguments the node's builder takes (``ph`` must be taken when not None)."""
    params = inspect.signature(hydra.utils.get_method(node["_target_"])).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return runtime
    if runtime.get("ph") is not None and "ph" not in params:
        raise ValueError(f"{node['_target_']}: this actor cannot take a port-Hamiltonian stage; use model/ph=none "
                         "or an actor with a `ph` argument (gaussian, diffusion)")
    return {k: v for k, v in runtime.items() if k in params}


def _env_cfg(env: Any) -> Any:
    """The `EnvConfig` behind a (transformed) CrowdNavEnv."""
    cfg = getattr(getattr(env, "base_env", env), "cfg", None)
    if cfg is None:
        raise TypeError("make_actor needs the env (make_env(cfg) / make_train_env(cfg)), not only its specs")
    return cfg


def make_critic(model_cfg: DictConfig, env: Any, actor: nn.Module | None = None) -> TensorDictModule:
    """``model_cfg.encoder`` (a fresh instance) + ``model_cfg.critic`` on ``env``'s specs -> the critic.

    With ``model.critic.share_encoder: true`` the critic reads the encoder of ``actor`` (required then).
    """
    sizes = observation_sizes(env)
    if model_cfg.critic.get("share_encoder", False):
        if actor is None:
            raise ValueError("model.critic.share_encoder=true: make_critic needs the actor whose encoder it shares")
        encoder = actor_encoder(actor)
    else:
        encoder = make_encoder(model_cfg.encoder, **sizes)
    critic = build(model_cfg.critic, encoder=encoder, history=sizes["history"])
    mirror = None if actor is None else find_mirror(actor)
    if value_head(critic) is not None and mirror is not None:
        critic = _canonical_critic(critic, mirror)
    return _place(critic, env, sizes["history"])


def _canonical_critic(chain: TensorDictSequential, mirror: SideMirror) -> TensorDictSequential:
    """A shared-encoder critic of a side-mirrored actor: its encoder stage runs in the actor's canonical frame
    (a `SideMirror` following ``mirror``'s canonical side), so V(s) from the robot_feat the actor wrote and V(s')
    from the chain (``write_values``' episode ends and rollout ends) read the same features."""
    out = TensorDictSequential(SideMirror(chain[0]).follow(mirror), chain[1])
    out.__dict__[SHARED_CRITIC] = True
    return out
