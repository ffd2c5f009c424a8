"""Export of a trained actor as a pure tensor function that runs without navidiff, Hydra or TensorDict.

`PolicyCore` replays the actor's TensorDict stages on plain tensors and returns its deterministic
action::

    (robot_rc (1, T, 9), agents_rc (1, T, N, 7), agent_mask (1, T, N), agent_is_static (1, T, N),
     preference (1, 3)) -> action (1, 2)

the window as `ObservationHistory` builds it and the actor's command in its own frame (robot-centric
for ``action_frame: robot``). The deterministic action is the one ``DeployPolicy`` takes: the
squashed median ``low + (high - low) (tanh(loc) + 1) / 2`` of the Gaussian actor (`BoxTanhNormal`),
the medoid candidate of the diffusion actor (`UniformTanhMixture`).

`export_policy` captures it with ``torch.export`` (static shapes: T and N are fixed by the example
inputs) and saves an ``ExportedProgram`` (``.pt2``) whose extra file ``navidiff.json`` holds what
the Planner needs (T, N, frames, robot and env settings). Loading needs only torch::

    ep = torch.export.load(path); action = ep.module()(robot_rc, agents_rc, mask, is_static, preference)

Policies with a port-Hamiltonian stage (experiments ``navistar_ph``, ``navidiff``) export on the
layer's fast path (``model.ph.fast: true``, the default), whose dH/dx is written in closed form. Its
reference path (``fast: false`` or ``debug``) takes ``torch.autograd.grad`` of the Hamiltonian at
inference time, which ``torch.export`` does not capture: such a policy is refused and deploys
eagerly (``Planner.from_checkpoint``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from tensordict.utils import NestedKey
from torch import Tensor, nn

from navidiff import keys
from navidiff.files import read_file
from navidiff.envs.transforms import AGENT_RC_DIM, ROBOT_RC_DIM, hist_key
from navidiff.models.heads import BoxTanhNormal
from navidiff.models.mirror import SideMirror, mirror_sign, reflect_action, reflect_inputs
from navidiff.models.mixture import UniformTanhMixture
from navidiff.models.stages import PortHamiltonianStage, from_pre_tanh

__all__ = ["META_FILE", "ExportError", "ExportedPolicy", "PolicyCore", "export_policy", "load_exported",
           "make_example_inputs"]

META_FILE = "navidiff.json"  # extra file of the .pt2 archive: the metadata below
_FRAME_KEYS = (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC)


class ExportError(RuntimeError):
    """The policy cannot be exported (the message says why and what to do instead)."""


def _leaves(module: nn.Module) -> list[TensorDictModule]:
    """The TensorDictModules of a (nested) TensorDictSequential, in execution order."""
    if isinstance(module, TensorDictSequential):
        return [leaf for m in module.module for leaf in _leaves(m)]
    if isinstance(module, TensorDictModule):
        return [module]
    raise ExportError(f"export: cannot replay a {type(module).__name__} stage on plain tensors")


class PolicyCore(nn.Module):
    """The actor's deterministic action from its robot-centric window, on plain tensors.

    in: robot_rc (B, T, 9), agents_rc (B, T, N, 7), agent_mask, agent_is_static (B, T, N) bool,
    preference (B, 3); out: action (B, 2) in the actor's frame. With ``history == 0`` the actor
    reads the flat keys: the newest frame of the window (pass T = 1).

    Args:
        actor: a navidiff ``ProbabilisticActor`` (`make_gaussian_actor` / `make_diffusion_actor`).
        history: T of the actor's window (0: flat keys).
        select: the DeployPolicy's `PreferenceSelect` (`navidiff.deploy.select`), applied to the deterministic
            action as there; None: the actor's own action.
    """

    def __init__(self, actor: TensorDictModule, history: int, select: nn.Module | None = None) -> None:
        super().__init__()
        self.select = select
        seq, dist = actor.module[0], actor.module[-1]
        self.mirror = isinstance(seq, SideMirror)  # side -1 rows run reflected (navidiff.models.mirror)
        self.canonical_side = seq.side() if self.mirror else 1.0  # -1: side +1 rows run reflected instead
        if self.mirror:
            seq = seq.module
        self.stages = nn.ModuleList(m.module for m in _leaves(seq))
        self._keys = [(list(m.in_keys), list(m.out_keys)) for m in _leaves(seq)]
        if any(isinstance(m, PortHamiltonianStage) and not (m.layer.fast and not m.layer.debug) for m in self.stages):
            raise ExportError(
                "export: this policy's port-Hamiltonian stage runs its reference path (model.ph.fast=false or "
                "debug), which differentiates the Hamiltonian with torch.autograd.grad at inference; torch.export "
                "cannot capture that. Set the layer's fast path (stage.layer.fast = True: the same actions, closed-form "
                "dH/dx) or deploy it eagerly: Planner.from_checkpoint(policy.pt)")
        self.mixture = dist.distribution_class is UniformTanhMixture
        if not self.mixture and dist.distribution_class is not BoxTanhNormal:
            raise ExportError(f"export: unsupported action distribution {dist.distribution_class.__name__} "
                              "(supported: BoxTanhNormal, UniformTanhMixture)")
        self._loc_key = dist.in_keys[dist.dist_keys.index("loc")] if hasattr(dist, "dist_keys") else dist.in_keys[0]
        low, high = dist.distribution_kwargs["low"], dist.distribution_kwargs["high"]
        self.register_buffer("low", torch.as_tensor(low).clone())
        self.register_buffer("high", torch.as_tensor(high).clone())
        self.history = int(history)

    def forward(self, robot_rc: Tensor, agents_rc: Tensor, mask: Tensor, is_static: Tensor,
                preference: Tensor) -> Tensor:
        window = (robot_rc, agents_rc, mask, is_static)
        values: dict[NestedKey, Tensor] = {keys.PREFERENCE: preference}
        for k, w in zip(_FRAME_KEYS, window):
            values[k] = w[:, -1]
            if self.history > 0:
                values[hist_key(k)] = w
        sign = mirror_sign(preference, self.canonical_side) if self.mirror else None
        if sign is not None:  # the SideMirror's canonical frame: side -1 rows reflected, the request read as +1
            values = reflect_inputs(values, sign, self.canonical_side)
        for stage, (in_keys, out_keys) in zip(self.stages, self._keys):
            out = stage(*(values[k] for k in in_keys))
            out = out if isinstance(out, tuple) else (out,)
            values.update(zip(out_keys, out))
        loc = values[self._loc_key]
        if sign is not None:  # the action parameters back in the world's frame
            loc = reflect_action(loc, sign)
        actions = from_pre_tanh(loc, self.low, self.high)
        if not self.mixture:
            action, candidates = actions, None
        else:
            cost = (actions.unsqueeze(-2) - actions.unsqueeze(-3)).norm(dim=-1).sum(-1)  # (B, K): medoid, as the mixture
            index = cost.argmin(-1)[:, None, None].expand(-1, 1, actions.shape[-1])
            action, candidates = actions.gather(-2, index).squeeze(-2), actions
        if self.select is None:
            return action
        return self.select.choose(action, candidates, agents_rc[:, -1], mask[:, -1], is_static[:, -1], robot_rc[:, -1],
                                  preference)


def make_example_inputs(history: int, n_agents: int, dtype: torch.dtype = torch.float32) -> tuple[Tensor, ...]:
    """Inputs of `PolicyCore` for one robot (T = max(history, 1)): a valid robot, the first half of the slots real."""
    t = max(int(history), 1)
    robot = torch.zeros(1, t, ROBOT_RC_DIM, dtype=dtype)
    robot[..., 0:2] = torch.tensor([4.0, 1.0], dtype=dtype)  # dg, v_pref
    robot[..., 3], robot[..., 6] = 0.3, 1.0  # radius, cos theta
    mask = torch.zeros(1, t, n_agents, dtype=torch.bool)
    mask[..., : (n_agents + 1) // 2] = True
    agents = torch.linspace(-1.0, 1.0, t * n_agents * AGENT_RC_DIM, dtype=dtype).view(1, t, n_agents, AGENT_RC_DIM)
    agents = agents * mask.unsqueeze(-1)
    preference = torch.tensor([[0.25, 0.0, 1.0]], dtype=dtype)
    return robot, agents, mask, torch.zeros_like(mask), preference


def _parts(policy: TensorDictModule, history: int | None
           ) -> tuple[TensorDictModule, int, bool, str, bool, nn.Module | None]:
    """(actor, history, use_heading, action frame, speed cap, preference selection or None) of a DeployPolicy, or
    of a bare actor (``history`` needed; no cap, no selection)."""
    from navidiff.deploy.policy import DeployPolicy, ObservationHistory
    from navidiff.deploy.select import PreferenceSelect

    if isinstance(policy, DeployPolicy):
        obs: ObservationHistory = policy.module[0].module
        select = next((m.module for m in policy.module[2:] if isinstance(m.module, PreferenceSelect)), None)
        return policy.module[1], obs.history, obs.use_heading, policy.action_frame, policy.speed_cap, select
    if history is None:
        raise ValueError("export_policy: pass history=T with a bare actor (a DeployPolicy carries it)")
    return policy, int(history), False, "robot", False, None


def export_policy(policy: TensorDictModule, example_inputs: Sequence[Tensor] | None, path: str | Path, *,
                  history: int | None = None, metadata: Mapping[str, Any] | None = None) -> Path:
    """``torch.export`` of `PolicyCore` (a DeployPolicy's actor, or a bare actor with ``history``) to ``path``.

    Args:
        policy: a `DeployPolicy` (its window length, heading use and action frame are recorded), or an actor
            (recorded as a holonomic, robot-frame actor: wrap other actors in a DeployPolicy first).
        example_inputs: the five `PolicyCore` inputs fixing T and N; None: `make_example_inputs` with
            ``metadata["n_agents"]``.
        path: the ``.pt2`` file written (parents created).
        history: T for a bare actor. metadata: extra JSON-able fields for ``navidiff.json`` (the Planner
            stores its settings there).

    Raises:
        ExportError: the policy has a port-Hamiltonian stage, or an action distribution without a known
            deterministic action.
    """
    actor, t, use_heading, frame, speed_cap, select = _parts(policy, history)
    core = PolicyCore(actor, t, select).eval()
    meta = dict(metadata or {})
    if example_inputs is None:
        if "n_agents" not in meta:
            raise ValueError("export_policy: pass example_inputs, or metadata with 'n_agents'")
        example_inputs = make_example_inputs(t, int(meta["n_agents"]))
    example_inputs = tuple(example_inputs)
    meta.update(history=t, n_agents=int(example_inputs[1].shape[-2]), use_heading=use_heading, action_frame=frame,
                speed_cap=speed_cap, mixture=core.mixture, select="none" if select is None else select.settings.mode,
                format="navidiff.deploy.export/1")
    with torch.no_grad():
        program = torch.export.export(core, example_inputs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.export.save(program, path, extra_files={META_FILE: json.dumps(meta)})
    return path


class ExportedPolicy:
    """A loaded export: ``__call__`` = the `PolicyCore` signature; ``meta`` = its ``navidiff.json``."""

    def __init__(self, module: nn.Module, meta: dict[str, Any]) -> None:
        self.module, self.meta = module, meta
        self.history, self.n_agents = int(meta["history"]), int(meta["n_agents"])

    def __call__(self, *inputs: Tensor) -> Tensor:
        with torch.no_grad():
            return self.module(*inputs)


def load_exported(path: str | Path) -> ExportedPolicy:
    """Loads `export_policy`'s file (torch only; no Hydra or navidiff config); raises naming a missing path."""
    path = Path(path)
    extra = {META_FILE: ""}
    program = read_file(path, "exported policy", loader=lambda p: torch.export.load(p, extra_files=extra))
    if not extra[META_FILE]:
        raise ValueError(f"exported policy {str(path)!r}: no {META_FILE} inside (not written by export_policy)")
    return ExportedPolicy(program.module(), json.loads(extra[META_FILE]))
