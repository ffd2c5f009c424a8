"""Learned reward for RLHF: B-Pref's ``gen_net`` ensemble trained with a Bradley-Terry loss.

The pieces, in the order a feedback round uses them:

* `reward_features` / `features_from_td`: the fixed-size per-step input, laid out by `feature_layout`.
* `RewardEnsemble`: ``members`` MLPs ``F -> 256 -> 256 -> 256 -> 1``, LeakyReLU and a tanh output.
* `bt_loss`: the Bradley-Terry cross-entropy on segment returns, with soft targets.
* `RewardModel`: ensemble + Adam + feature config; `train`, `accuracy`, `disagreement`,
  `select_by_disagreement`, `state_dict`.
* `RewardRelabel` (env / replay-buffer transform) and `relabel_buffer` (PEBBLE's
  ``relabel_with_predictor``): write ``("next", "reward")`` from the ensemble mean.

Preference convention: ``pref`` is the probability that the *right* segment is better:
0 = left better, 1 = right better, 0.5 = equal (B-Pref's label -1).
"""
from __future__ import annotations

import copy
import itertools
import math
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.envs.transforms import Transform

from navidiff.envs.transforms import ROBOT_RC_DIM, robot_centric
from navidiff.rlhf.teachers import preference_terms
from navidiff.keys import (
    ACTION, AGENT_IS_STATIC, AGENT_MASK, AGENTS, ENV_REWARD, EVENT, EVENT_COLLISION, EVENT_SUCCESS, NEXT, PREFERENCE,
    REWARD, ROBOT_STATE,
)

__all__ = [
    "ABSORBING", "ACTION_FRAMES", "ACTION_SOURCES", "RewardEnsemble", "RewardModel", "RewardRelabel", "bt_loss",
    "feature_layout", "features_from_td", "keep_outcomes", "relabel_buffer", "reward_feature_dim", "reward_features",
]

ABSORBING = "absorbing"  # (S, H) bool: padding step after a terminated episode (navidiff.rlhf.segments)
ACTION_FRAMES = ("world", "robot")  # frames of an action tensor given to `reward_features`
# where a tensordict's step action comes from: ``action_key`` in one of ACTION_FRAMES, or "executed":
# the world velocity of ``("next", ROBOT_STATE)``, which is what navidiff.rlhf.segments stores as ACTION
ACTION_SOURCES = (*ACTION_FRAMES, "executed")
_SLOT = 7  # per neighbour: [px', py', vx', vy', radius, gap, present]


COMPLIANCE_SIDE_RADIUS = 1.5  # m: humans within this centre distance count as being passed (the teachers' default)


def reward_feature_dim(k: int = 5, compliance: bool = False) -> int:
    """Width F of `reward_features`: robot 9 + (k humans + 1 static) x 7 + preference 3 + action 2 + flag 1
    (+ 3 compliance inputs)."""
    return ROBOT_RC_DIM + (k + 1) * _SLOT + 3 + 2 + 1 + (3 if compliance else 0)


def feature_layout(k: int = 5, compliance: bool = False) -> dict[str, slice]:
    """Where each part sits in the last dim of `reward_features` (``humans`` holds k slots of 7)."""
    sizes = {"robot": ROBOT_RC_DIM, "humans": k * _SLOT, "static": _SLOT, "preference": 3, "action": 2,
             "absorbing": 1, **({"compliance": 3} if compliance else {})}
    ends = list(itertools.accumulate(sizes.values()))
    return {name: slice(end - size, end) for (name, size), end in zip(sizes.items(), ends)}


def _nearest(agents_rc: Tensor, candidate: Tensor, k: int) -> Tensor:
    """(..., N, 7) robot-centric agents -> (..., k, 7) slots of the k candidates with the smallest gap."""
    gap = agents_rc[..., 5] - agents_rc[..., 6]  # boundary distance = centre distance - radius sum
    key = torch.where(candidate, gap, torch.full_like(gap, math.inf))
    n = key.shape[-1]
    if n < k:  # fewer agent rows than slots: pad with never-chosen rows
        key = F.pad(key, (0, k - n), value=math.inf)
        agents_rc = F.pad(agents_rc, (0, 0, 0, k - n))
    dist, idx = torch.topk(key, k, dim=-1, largest=False, sorted=True)  # dist = gap, inf where absent
    rows = torch.gather(agents_rc, -2, idx.unsqueeze(-1).expand(*idx.shape, agents_rc.shape[-1]))
    present = torch.isfinite(dist).unsqueeze(-1)
    slot = torch.cat([rows[..., 0:5], dist.unsqueeze(-1)], dim=-1)
    slot = torch.where(present, slot, torch.zeros_like(slot))  # absent slots are all zero
    return torch.cat([slot, present.to(slot.dtype)], dim=-1)


def reward_features(
    robot_state: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor, preference: Tensor, action: Tensor,
    absorbing: Tensor | None = None, k: int = 5, use_heading: bool = True, action_frame: str = "world",
    compliance: bool = False,
) -> Tensor:
    """Fixed-size reward-model input of one step, on any leading dims ``...``.

    Args:
        robot_state: (..., 9) world-frame ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``.
        agents: (..., N, 5) ``[px, py, vx, vy, radius]``; mask / is_static: (..., N) bool.
        preference: (..., 3); action: (..., 2) holonomic velocity command, in ``action_frame``
            ("world", or "robot" = the robot-centric frame, +x towards the goal, left unrotated).
        absorbing: (...) bool, None = no absorbing steps.
        k: number of human slots; use_heading: as in `robot_centric` (False for holonomic robots).
        compliance: also the step's three preference quantities (`navidiff.rlhf.teachers.preference_terms`:
            the gap short of the preferred social distance in m, the speed's deviation from the preferred
            one over ``v_pref``, the humans within 1.5 m ahead passed on the wrong side), 0 on absorbing
            steps: the basis of what the preference is about, so the model need not discover it.

    Returns:
        (..., `reward_feature_dim(k)`) laid out as `feature_layout(k)`: ``robot_rc`` (9); k human slots and
        one static-obstacle slot of ``[px', py', vx', vy', radius, gap, present]`` (robot-centric,
        gap = centre distance - radius sum, nearest first by gap, absent slots zero); preference (3);
        the robot-centric action divided by ``v_pref`` (2); the absorbing flag (1); with ``compliance``
        the three quantities above (3). Padded agents
        (mask False) never enter, whatever their values; the order of agents does not matter
        (up to exact ties in gap).
    """
    if action_frame not in ACTION_FRAMES:
        raise ValueError(f"action_frame={action_frame!r}: allowed: {', '.join(ACTION_FRAMES)}")
    dtype = robot_state.dtype
    mask = mask.bool()
    agents = torch.where(mask.unsqueeze(-1), agents, torch.zeros_like(agents))  # padding may hold NaN
    robot_rc, agents_rc = robot_centric(robot_state, agents, mask, use_heading)
    is_static = is_static.bool()
    humans = _nearest(agents_rc, mask & ~is_static, k).flatten(-2)
    static = _nearest(agents_rc, mask & is_static, 1).flatten(-2)
    action = action.to(dtype)
    to_goal = robot_state[..., 5:7] - robot_state[..., 0:2]
    rot = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    c, s = torch.cos(rot), torch.sin(rot)
    ax, ay = action[..., 0], action[..., 1]
    if action_frame == "world":
        world, action = action, torch.stack((ax * c + ay * s, ay * c - ax * s), dim=-1)
    else:
        world = torch.stack((ax * c - ay * s, ax * s + ay * c), dim=-1)
    v_pref = robot_state[..., 7:8].clamp_min(1e-6)
    action = action / v_pref
    if absorbing is None:
        flag = torch.zeros_like(robot_state[..., :1])
    else:
        flag = absorbing.to(dtype).unsqueeze(-1)
    parts = [robot_rc, humans, static, preference.to(dtype), action, flag]
    if compliance:
        dist, speed, side = preference_terms(robot_state, agents, mask & ~is_static, preference.to(dtype), world,
                                             COMPLIANCE_SIDE_RADIUS)
        terms = torch.stack([dist, speed / v_pref[..., 0], side.to(dtype)], dim=-1)
        parts.append(terms * (1.0 - flag))
    return torch.cat(parts, dim=-1)


def features_from_td(
    td: TensorDictBase, k: int = 5, use_heading: bool = True, action_key: Any = ACTION,
    action_frame: str = "world", next_td: TensorDictBase | None = None, compliance: bool = False,
) -> Tensor:
    """`reward_features` of the root keys of ``td``: segments (S, H) or transitions (B,).

    ``ABSORBING`` is optional (absent: 0). ``action_frame`` is one of `ACTION_SOURCES`; "executed"
    ignores ``action_key`` and reads the velocity of ``next_td`` (default ``td["next"]``).
    """
    if action_frame not in ACTION_SOURCES:
        raise ValueError(f"action_frame={action_frame!r}: allowed: {', '.join(ACTION_SOURCES)}")
    state = [ROBOT_STATE, AGENTS, AGENT_MASK, AGENT_IS_STATIC, PREFERENCE]
    needed = state if action_frame == "executed" else [*state, action_key]
    missing = [key for key in needed if td.get(key, None) is None]
    if missing:
        raise KeyError(f"reward features need {state} and the action; missing from the tensordict: {missing}")
    if action_frame == "executed":
        nxt = td.get(NEXT) if next_td is None else next_td
        action, action_frame = nxt.get(ROBOT_STATE)[..., 2:4], "world"
    else:
        action = td.get(action_key)
    robot, agents, mask, is_static, pref = (td.get(key) for key in state)
    return reward_features(robot, agents, mask, is_static, pref, action, td.get(ABSORBING, None),
                           k=k, use_heading=use_heading, action_frame=action_frame, compliance=compliance)


class RewardEnsemble(nn.Module):
    """B-Pref ``gen_net`` ensemble: features (..., F) -> per-member per-step rewards (..., members) in (-1, 1).

    ``generator``: draws the initial weights (nn.Linear's default distribution); None = global RNG.
    """

    def __init__(
        self, in_dim: int, members: int = 3, hidden: int = 256, layers: int = 3,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        def mlp() -> nn.Sequential:
            if layers == 0:  # linear in the features, unbounded (`RewardModel` net="linear")
                return nn.Sequential(nn.Linear(in_dim, 1, bias=False))
            dims = [in_dim] + [hidden] * layers
            body = [m for a, b in zip(dims[:-1], dims[1:]) for m in (nn.Linear(a, b), nn.LeakyReLU())]
            return nn.Sequential(*body, nn.Linear(hidden, 1), nn.Tanh())
        self.members = nn.ModuleList(mlp() for _ in range(members))
        if generator is not None:
            for lin in (m for m in self.modules() if isinstance(m, nn.Linear)):
                bound = 1.0 / math.sqrt(lin.in_features)
                nn.init.uniform_(lin.weight, -bound, bound, generator=generator)
                if lin.bias is not None:
                    nn.init.uniform_(lin.bias, -bound, bound, generator=generator)

    def forward(self, features: Tensor) -> Tensor:
        return torch.stack([m(features).squeeze(-1) for m in self.members], dim=-1)

    def mean(self, features: Tensor) -> Tensor:
        """Ensemble-mean per-step reward (...): the reward the RL agent sees."""
        return self(features).mean(-1)


def bt_loss(r_left: Tensor, r_right: Tensor, pref: Tensor, offset: Tensor | None = None) -> Tensor:
    """Bradley-Terry cross-entropy on segment returns, mean over pairs.

    ``r_left`` / ``r_right``: per-step rewards (P, H) (summed over H) or returns (P,); ``pref`` (P,)
    in [0, 1]. Loss = -[(1-pref) log sigmoid(R_l - R_r) + pref log sigmoid(R_r - R_l)]. Absorbing
    steps are summed like any other: their features carry the flag, so the model can learn
    their value rather than the loss hiding them. ``offset`` (P,): a known part of ``R_r - R_l``
    added to the logit (the env-return difference when the model learns a residual on the env reward).
    """
    if r_left.ndim == pref.ndim + 1:
        r_left, r_right = r_left.sum(-1), r_right.sum(-1)
    if r_left.shape != pref.shape or r_right.shape != pref.shape:
        raise ValueError(f"bt_loss: returns {tuple(r_left.shape)}/{tuple(r_right.shape)} vs pref {tuple(pref.shape)}")
    logit = r_right - r_left if offset is None else r_right - r_left + offset.to(r_left.dtype)
    return F.binary_cross_entropy_with_logits(logit, pref.to(r_left.dtype))


def _acc_counts(r_left: Tensor, r_right: Tensor, pref: Tensor) -> tuple[float, int]:
    """(correct, counted) over the non-equal labels."""
    keep = pref != 0.5
    correct = ((r_right > r_left) == (pref > 0.5)) & keep
    return float(correct.sum()), int(keep.sum())


SELECT_BY = ("accuracy", "loss")  # RewardModel.train select_by: the held-out score that keeps an epoch
NETS = ("mlp", "linear")  # RewardModel net: B-Pref's gen_net | weights on the compliance inputs only


class RewardModel:
    """Ensemble + Adam + feature config of the learned reward (one feedback loop's state).

    Not an ``nn.Module`` (its `train` is the fitting loop); ``self.ensemble`` is the module.
    ``feature_dim`` defaults to `reward_feature_dim(k, compliance)`; pass it to train on other features.
    ``net="linear"`` (needs ``compliance``): each member is ``w . [dist, speed, side]`` of the step's
    compliance inputs (3 weights, no bias, unbounded) -- how much the teacher minds each preference
    term, on the scale of the other reward; ``zero_output``: every member starts at reward 0.
    """

    def __init__(
        self, feature_dim: int | None = None, *, k: int = 5, use_heading: bool = True, members: int = 3,
        hidden: int = 256, lr: float = 3e-4, generator: torch.Generator | None = None, compliance: bool = False,
        zero_output: bool = False, net: str = "mlp",
    ) -> None:
        for name, value in (("k", k), ("members", members), ("hidden", hidden)):
            if value < 1:
                raise ValueError(f"RewardModel {name}={value}: must be >= 1")
        if net not in NETS or (net == "linear" and not compliance):
            raise ValueError(f"RewardModel net={net!r}: allowed: {', '.join(NETS)} (linear needs compliance=True)")
        dim = reward_feature_dim(k, compliance) if feature_dim is None else int(feature_dim)
        self.config = {"feature_dim": dim, "k": k, "use_heading": use_heading, "members": members,
                       "hidden": hidden, "lr": lr, "compliance": compliance, "net": net}
        self._inputs = feature_layout(k, True)["compliance"] if net == "linear" else slice(None)
        self.ensemble = RewardEnsemble(3 if net == "linear" else dim, members, hidden,
                                       layers=0 if net == "linear" else 3, generator=generator)
        if zero_output:  # every member starts at reward 0 (a residual on the env reward starts as the env reward)
            with torch.no_grad():
                for member in self.ensemble.members:
                    last = [m for m in member if isinstance(m, nn.Linear)][-1]
                    last.weight.zero_()
                    if last.bias is not None:
                        last.bias.zero_()
        self.optimizer = torch.optim.Adam(self.ensemble.parameters(), lr=lr)

    # --- inference --------------------------------------------------------------------------------
    def features(
        self, td: TensorDictBase, action_key: Any = ACTION, action_frame: str = "world",
        next_td: TensorDictBase | None = None,
    ) -> Tensor:
        """`features_from_td` with this model's ``k`` and ``use_heading``."""
        return features_from_td(td, self.config["k"], self.config["use_heading"], action_key, action_frame, next_td,
                                self.config.get("compliance", False))

    def linear_weights(self) -> Tensor | None:
        """(3,) float64: the ensemble-mean per-step reward of one unit of the gap shortfall (m), the speed
        deviation and the wrong-side flag (``net="linear"``; 0 when zero-started and not fitted); None for the MLP."""
        if self.config["net"] != "linear":
            return None
        unit = torch.zeros(3, self.config["feature_dim"], dtype=torch.float64)
        unit[:, self._inputs] = torch.eye(3, dtype=torch.float64)
        return self.predict(unit).double()

    def _check(self, feats: Tensor) -> Tensor:
        if feats.shape[-1] != self.config["feature_dim"]:
            raise ValueError(f"features have width {feats.shape[-1]}; the model expects {self.config['feature_dim']}")
        param = next(self.ensemble.parameters())
        return feats[..., self._inputs].to(param.device, param.dtype)

    @torch.no_grad()
    def predict(self, feats: Tensor) -> Tensor:
        """Ensemble-mean per-step reward (...) of features (..., F)."""
        return self.ensemble.mean(self._check(feats))

    @torch.no_grad()
    def _returns(self, left: Tensor, right: Tensor) -> tuple[Tensor, Tensor]:
        """Per-member segment returns (P, members) of (P, H, F) features."""
        return self.ensemble(self._check(left)).sum(-2), self.ensemble(self._check(right)).sum(-2)

    def accuracy(self, left: Tensor, right: Tensor, prefs: Tensor, offset: Tensor | None = None) -> float:
        """Share of non-equal labels whose better segment has the higher ensemble-mean return (nan if none);
        ``offset`` as in `bt_loss`."""
        return self._accuracy(self._check(left), self._check(right), prefs, offset)

    @torch.no_grad()
    def _accuracy(self, left: Tensor, right: Tensor, prefs: Tensor, offset: Tensor | None) -> float:
        """`accuracy` of ensemble inputs (`_check`-ed features)."""
        r_l, r_r = self.ensemble(left).sum(-2), self.ensemble(right).sum(-2)
        r_r = r_r.mean(-1) if offset is None else r_r.mean(-1) + offset.to(r_r.device, r_r.dtype)
        correct, count = _acc_counts(r_l.mean(-1), r_r, prefs.to(r_l.device))
        return correct / count if count else math.nan

    def disagreement(self, left: Tensor, right: Tensor, offset: Tensor | None = None) -> Tensor:
        """(P,) std over members (population std, as B-Pref's ``np.std``) of P(right better); ``offset`` as
        in `bt_loss` (it shifts every member's logit alike, so it moves the std only through the sigmoid)."""
        r_l, r_r = self._returns(left, right)
        logit = r_r - r_l if offset is None else r_r - r_l + offset.to(r_r.device, r_r.dtype).unsqueeze(-1)
        return torch.sigmoid(logit).std(dim=-1, correction=0)

    def select_by_disagreement(self, left: Tensor, right: Tensor, count: int, offset: Tensor | None = None) -> Tensor:
        """Indices (count,) of the most disputed pairs, most disputed first (B-Pref ``feed_type`` 1)."""
        d = self.disagreement(left, right, offset)
        return torch.topk(d, min(int(count), d.shape[0])).indices

    # --- training ---------------------------------------------------------------------------------
    def train(
        self, left: Tensor, right: Tensor, prefs: Tensor, epochs: int = 200, batch: int = 128,
        generator: torch.Generator | None = None, val_fraction: float = 0.1, patience: int = 10,
        target_acc: float = 0.97, offset: Tensor | None = None, select_by: str = "accuracy",
    ) -> dict[str, Any]:
        """Fits the ensemble on labelled pairs; keeps the weights of the best held-out epoch.

        Args:
            left, right: (P, H, F) segment features; prefs: (P,) in [0, 1] (0.5 = equal).
            epochs, batch: at most ``epochs`` passes, minibatches of ``batch`` pairs; every member
                walks its own permutation of the same training pairs (B-Pref: not a bootstrap).
            generator: drives the train/val split and the shuffles (None: a fresh generator, seed 0).
            val_fraction: share of pairs held out for early stopping (0: use training accuracy).
            patience, target_acc: stop once the held-out accuracy exceeds ``target_acc`` or the score has
                not improved for ``patience`` epochs.
            select_by: the score of an epoch: ``accuracy`` (held-out accuracy, B-Pref's; the first epoch
                that reaches the best is kept, so once held-out accuracy saturates the weights stop where
                they first got there) or ``loss`` (minus the held-out Bradley-Terry loss, mean over members:
                the weights go on fitting while the held-out likelihood improves).
            offset: (P,) known part of each pair's return difference (right - left), as in `bt_loss`;
                None = 0 (the model carries the whole reward).

        Returns:
            ``{"loss", "train_acc", "val_acc"}`` per-epoch lists (loss summed over members, mean over
            pairs), ``"best_epoch"``, ``"best_acc"``, ``"stop"`` ("target" / "patience" / "epochs"),
            ``"val_idx"`` (held-out pair indices), ``"val_loss"`` per epoch.
        """
        if select_by not in SELECT_BY:
            raise ValueError(f"train: select_by={select_by!r}: allowed: {', '.join(SELECT_BY)}")
        left, right = self._check(left), self._check(right)
        prefs = prefs.to(left.device, left.dtype)
        offset = torch.zeros_like(prefs) if offset is None else offset.to(left.device, left.dtype)
        if offset.shape != prefs.shape:
            raise ValueError(f"train: offset {tuple(offset.shape)} must match prefs {tuple(prefs.shape)}")
        if not (left.shape == right.shape and left.ndim == 3 and prefs.shape == left.shape[:1]):
            raise ValueError(f"train: left/right (P, H, F), prefs (P,); got {tuple(left.shape)}, "
                             f"{tuple(right.shape)}, {tuple(prefs.shape)}")
        if ((prefs < 0) | (prefs > 1)).any():
            raise ValueError("train: prefs must lie in [0, 1] (0 left better, 1 right better, 0.5 equal)")
        n = prefs.shape[0]
        if n < 1:
            raise ValueError("train: no labelled pairs")
        g = generator if generator is not None else torch.Generator().manual_seed(0)
        perm = torch.randperm(n, generator=g)
        n_val = min(max(int(round(n * val_fraction)), 1 if val_fraction > 0 else 0), n - 1)
        val_idx, train_idx = perm[:n_val], perm[n_val:]
        members = self.ensemble.members
        hist: dict[str, Any] = {"loss": [], "train_acc": [], "val_acc": [], "val_loss": [], "best_epoch": -1,
                                "best_acc": -math.inf, "stop": "epochs", "val_idx": val_idx}
        best_state, since_best, best_score = copy.deepcopy(self.ensemble.state_dict()), 0, -math.inf
        for epoch in range(epochs):
            self.ensemble.train()
            orders = [train_idx[torch.randperm(train_idx.numel(), generator=g)] for _ in members]
            loss_sum, correct, counted = 0.0, 0.0, 0
            for start in range(0, train_idx.numel(), batch):
                loss = left.new_zeros(())
                for member, order in zip(members, orders):
                    idx = order[start:start + batch].to(left.device)
                    r = member(torch.cat([left[idx], right[idx]])).squeeze(-1).sum(-1)
                    r_l, r_r = r.chunk(2)
                    member_loss = bt_loss(r_l, r_r, prefs[idx], offset[idx])
                    loss = loss + member_loss
                    c, m = _acc_counts(r_l.detach(), r_r.detach() + offset[idx], prefs[idx])
                    correct, counted = correct + c, counted + m
                    loss_sum += float(member_loss.detach()) * idx.numel()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
            self.ensemble.eval()
            train_acc = correct / counted if counted else math.nan
            val_acc = self._accuracy(left[val_idx], right[val_idx], prefs[val_idx], offset[val_idx]) if n_val else math.nan
            hist["loss"].append(loss_sum / train_idx.numel())
            hist["train_acc"].append(train_acc)
            hist["val_acc"].append(val_acc)
            val_loss = self._val_loss(left[val_idx], right[val_idx], prefs[val_idx], offset[val_idx]) if n_val else math.nan
            hist["val_loss"].append(val_loss)
            acc = train_acc if math.isnan(val_acc) else val_acc
            score = acc if select_by == "accuracy" else -(hist["loss"][-1] if math.isnan(val_loss) else val_loss)
            if score > best_score:
                best_score, hist["best_acc"], hist["best_epoch"], since_best = score, acc, epoch, 0
                best_state = copy.deepcopy(self.ensemble.state_dict())
            else:
                since_best += 1
            stop = "target" if acc > target_acc else "patience" if since_best >= patience else None
            if stop is not None:
                hist["stop"] = stop
                break
        self.ensemble.load_state_dict(best_state)
        return hist

    @torch.no_grad()
    def _val_loss(self, left: Tensor, right: Tensor, prefs: Tensor, offset: Tensor) -> float:
        """Held-out Bradley-Terry loss of ensemble inputs, mean over members."""
        losses = [bt_loss(m(left).squeeze(-1).sum(-1), m(right).squeeze(-1).sum(-1), prefs, offset)
                  for m in self.ensemble.members]
        return float(torch.stack(losses).mean())

    # --- checkpoints ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """``{"config", "ensemble", "optimizer"}``; the caller saves it (atomically)."""
        return {"config": dict(self.config), "ensemble": self.ensemble.state_dict(),
                "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, value in state["config"].items():
            if name != "lr" and self.config.get(name, {"net": "mlp"}.get(name, False)) != value:
                raise ValueError(
                    f"reward-model checkpoint has {name}={value!r}, this model has {self.config.get(name)!r}"
                )
        self.ensemble.load_state_dict(state["ensemble"])
        self.optimizer.load_state_dict(state["optimizer"])

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> RewardModel:
        cfg = state["config"]
        model = cls(cfg["feature_dim"], k=cfg["k"], use_heading=cfg["use_heading"], members=cfg["members"],
                    hidden=cfg["hidden"], lr=cfg["lr"], compliance=cfg.get("compliance", False),
                    net=cfg.get("net", "mlp"))
        model.load_state_dict(state)
        return model


def keep_outcomes(reward: Tensor, event: Tensor, terminal: tuple[float, float]) -> Tensor:
    """``reward`` with the steps whose ``event`` is a success / collision set to ``terminal`` = (success reward,
    collision penalty): the env's outcome kept where the model gives every other step (learned_reward=social)."""
    return torch.where(event == EVENT_SUCCESS, terminal[0], torch.where(event == EVENT_COLLISION, terminal[1], reward))


class RewardRelabel(Transform):
    """Learned reward as a transform: ``("next", REWARD)`` (B, 1) <- ensemble mean of the step features.

    Reads the root (pre-action) ``ROBOT_STATE``, ``AGENTS``, ``AGENT_MASK``, ``AGENT_IS_STATIC``,
    ``PREFERENCE``, the action (``action_key`` in ``action_frame``, or the executed velocity of
    ``("next", ROBOT_STATE)`` for "executed", the action of navidiff.rlhf.segments) and the optional
    root ``ABSORBING``. In a `TransformedEnv` it runs after the inverse transforms, so behind
    `RobotCentricAction` it sees a world-frame ``ACTION`` while the stored one is robot-frame.
    `forward` (offline, or as a replay-buffer transform) relabels a batch of transitions.
    ``residual``: the model is a correction to the env reward, read from ``("next", ENV_REWARD)``.
    """

    def __init__(self, model: RewardModel, action_key: Any = ACTION, action_frame: str = "world",
                 terminal: tuple[float, float] | None = None, residual: bool = False) -> None:
        if action_frame not in ACTION_SOURCES:
            raise ValueError(f"action_frame={action_frame!r}: allowed: {', '.join(ACTION_SOURCES)}")
        if residual and terminal is not None:
            raise ValueError("RewardRelabel: residual (env reward + model) and terminal (outcome steps keep the env's "
                             "outcome) are exclusive")
        super().__init__(in_keys=[], out_keys=[])
        self.model, self.action_key, self.action_frame, self.terminal = model, action_key, action_frame, terminal
        self.residual = residual

    def reward(self, td: TensorDictBase, next_td: TensorDictBase, like: Tensor | None) -> Tensor:
        """Ensemble mean of the step, shaped and typed as ``like`` (None: (..., 1)); with ``terminal`` =
        (success reward, collision penalty) the steps whose ``("next", EVENT)`` is a success / collision
        get those instead (the env's outcome kept, the learned model for every other step); with
        ``residual`` the env reward ``("next", ENV_REWARD)`` plus the model."""
        r = self.model.predict(self.model.features(td, self.action_key, self.action_frame, next_td))
        if self.residual:
            env_r = next_td.get(ENV_REWARD, None)
            if env_r is None:
                raise KeyError(f"RewardRelabel(residual=True) needs the env reward at ('next', {ENV_REWARD!r})")
            r = r + env_r.reshape(r.shape).to(r.dtype)
        if self.terminal is not None:
            r = keep_outcomes(r, next_td.get(EVENT).reshape(r.shape), self.terminal)
        return r.unsqueeze(-1) if like is None else r.reshape(like.shape).to(like.device, like.dtype)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = self.reward(tensordict, next_tensordict, next_tensordict.get(REWARD, None))
        return next_tensordict.set(REWARD, reward)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        nxt = tensordict.get(NEXT)
        return tensordict.set((NEXT, REWARD), self.reward(tensordict, nxt, nxt.get(REWARD, None)))


def relabel_buffer(
    buffer_or_td: Any, model: RewardModel, chunk: int = 4096, action_key: Any = ACTION, action_frame: str = "world",
    terminal: tuple[float, float] | None = None, residual: bool = False,
) -> Any:
    """Rewrites ``("next", REWARD)`` of every stored transition in place, ``chunk`` rows at a time.

    ``buffer_or_td``: a TensorDict with the transitions along dim 0, or a torchrl replay buffer on a
    tensor storage (its ``storage`` is read and written directly: no buffer transforms, no change
    to the cursor, the length or the sampler). Nothing but that reward changes. ``action_key`` and
    ``action_frame``, ``terminal`` and ``residual`` as in `RewardRelabel`. Returns the input.
    """
    if chunk < 1:
        raise ValueError(f"relabel_buffer chunk={chunk}: must be >= 1")
    relabel, key = RewardRelabel(model, action_key, action_frame, terminal, residual), (NEXT, REWARD)
    if isinstance(buffer_or_td, TensorDictBase):
        td = buffer_or_td
        for start in range(0, td.shape[0], chunk):
            part = td[start:start + chunk]
            td.set_at_(key, relabel.reward(part, part.get(NEXT), part.get(key)), slice(start, start + chunk))
        return td
    storage = buffer_or_td.storage
    if len(storage) == 0:
        return buffer_or_td
    stored = storage[:]  # the filled rows, as views
    if not isinstance(stored, TensorDictBase):
        raise TypeError(f"relabel_buffer needs a tensordict storage, not {type(storage).__name__}")
    for start in range(0, stored.shape[0], chunk):
        sl = slice(start, min(start + chunk, stored.shape[0]))
        part = stored[sl]
        reward = relabel.reward(part, part.get(NEXT), part.get(key))
        storage[sl] = part.empty().set(key, reward)  # Storage.__setitem__ = set(..., set_cursor=False)
    return buffer_or_td
