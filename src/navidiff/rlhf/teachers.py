"""Scripted B-Pref teachers that label segment pairs from a known "true" social reward.

`social_reward` is the ground truth the teachers see (versioned by `TEACHER_REWARD_VERSION`), and
`Teacher.label` applies B-Pref's rules (Lee et al. 2021, ``get_label``) to the returns of two
segments. Labels follow B-Pref: 0.0 = left (first) segment better, 1.0 = right better,
0.5 = equally good; skipped queries are flagged (their pref is NaN).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDictBase
from torch import Tensor

from navidiff import keys
from navidiff.rlhf.segments import ABSORBING

TEACHER_REWARD_VERSION = "navidiff-pref-v1"

__all__ = [
    "TEACHERS",
    "TEACHER_REWARD_VERSION",
    "SocialRewardConfig",
    "Teacher",
    "make_teacher",
    "preference_terms",
    "social_reward",
    "uniform_queries",
]


@dataclass
class SocialRewardConfig:
    """Weights of the preference terms of `social_reward` (version ``navidiff-pref-v1``).

    Each term is a rate per second times ``dt``, so it is on the scale of the navistar discomfort
    term ``(d_min - 0.25) * 10 * dt`` of the env reward:

    - ``w_dist``: per metre the robot-human gap falls short of the preferred social distance
      (10, the navistar discomfort scale, so a violated preference costs what discomfort does);
    - ``w_speed``: per m/s of deviation from ``speed_fraction * v_pref`` (1: at most ~0.25 a step);
    - ``w_side``: per human passed on the wrong side (1);
    - ``side_radius``: m, centre distance within which a human ahead counts as being passed (1.5);
    - ``dt``: s, the control step (0.25, the env's ``time_step``).
    """

    w_dist: float = 10.0
    w_speed: float = 1.0
    w_side: float = 1.0
    side_radius: float = 1.5
    dt: float = 0.25


def social_reward(segment: TensorDictBase, cfg: SocialRewardConfig | None = None) -> Tensor:
    """True per-step reward of segments, ``navidiff-pref-v1``.

    ``r = REWARD - dt * (w_dist * dist + w_speed * speed + w_side * side)`` on real steps, 0 on
    absorbing ones, with (humans = real, non-static agents; the robot state of the step is the one
    before its action, the velocity ``v`` is the executed ``ACTION``):

    - ``dist = max(0, social_distance - gap)``, ``gap`` the smallest robot-human boundary distance
      ``|p_h - p_r| - r_h - r_r`` (no humans: 0);
    - ``speed = | |v| - speed_fraction * v_pref |``;
    - ``side`` (only when ``passing_side`` != 0 and the robot moves): the number of humans within
      ``side_radius`` (centre distance) and ahead (``v . (p_h - p_r) > 0``) on the wrong side.
      ``passing_side`` = +1 (pass on the right) keeps humans on the robot's left, where
      ``cross(v, p_h - p_r) > 0``; -1 the opposite; a human exactly on the heading line is on no side.

    Args:
        segment: (..., H) TensorDict with the segment keys (``navidiff.rlhf.segments``);
            ``ABSORBING`` missing = all steps real.
        cfg: weights (defaults when None).

    Returns:
        (..., H) reward.
    """
    cfg = cfg or SocialRewardConfig()
    humans = segment.get(keys.AGENT_MASK) & ~segment.get(keys.AGENT_IS_STATIC)
    reward = segment.get(keys.REWARD).reshape(segment.batch_size)
    absorbing = segment.get(ABSORBING, None)
    dist, speed, side = preference_terms(segment.get(keys.ROBOT_STATE), segment.get(keys.AGENTS), humans,
                                         segment.get(keys.PREFERENCE), segment.get(keys.ACTION), cfg.side_radius)
    side = side.to(reward.dtype)
    r = reward - cfg.dt * (cfg.w_dist * dist + cfg.w_speed * speed + cfg.w_side * side)
    return r if absorbing is None else torch.where(absorbing, 0.0, r)


def preference_terms(
    robot: Tensor, agents: Tensor, humans: Tensor, pref: Tensor, vel: Tensor, side_radius: float = 1.5,
) -> tuple[Tensor, Tensor, Tensor]:
    """The three per-step preference terms of `social_reward` (``dist``, ``speed``, ``side``), each (...).

    Args:
        robot: (..., 9) world-frame robot state before the step; agents: (..., N, 5); humans: (..., N)
            bool, the real non-static agents; pref: (..., 3) ``[social_distance, passing_side,
            speed_fraction]``; vel: (..., 2) the executed world-frame velocity; side_radius: m.
    """
    rel = agents[..., 0:2] - robot[..., None, 0:2]  # (..., N, 2)
    centre = torch.linalg.vector_norm(rel, dim=-1)
    gap = (centre - agents[..., 4] - robot[..., None, 4]).masked_fill(~humans, float("inf")).amin(-1)
    dist = torch.where(humans.any(-1), (pref[..., 0] - gap).clamp_min(0.0), 0.0)

    speed_now = torch.linalg.vector_norm(vel, dim=-1)
    speed = (speed_now - pref[..., 2] * robot[..., 7]).abs()

    heading = vel / speed_now.clamp_min(1e-9).unsqueeze(-1)
    ahead = (rel * heading.unsqueeze(-2)).sum(-1) > 0
    cross = heading[..., None, 0] * rel[..., 1] - heading[..., None, 1] * rel[..., 0]
    wrong = pref[..., None, 1] * cross < 0  # side 0 never matches
    moving = (speed_now > 1e-9).unsqueeze(-1)
    side = (humans & moving & (centre < side_radius) & ahead & wrong).sum(-1)
    return dist, speed, side


@dataclass(frozen=True)
class Teacher:
    """A B-Pref scripted teacher.

    Attributes:
        name: label of the teacher (stored with each label).
        beta: -1 = rational (the higher return wins); > 0 = Bradley-Terry with
            ``P(right better) = sigmoid(beta * (R_right - R_left))`` on raw (unnormalised) returns,
            so beta is relative to the reward scale.
        gamma: myopic discount, step k of H weighted ``gamma ** (H - 1 - k)`` (1 = none).
        eps_mistake: probability of flipping a 0/1 label.
        eps_skip: skip when both returns are below ``eps_skip * scale`` (0 = never).
        eps_equal: label 0.5 when ``|R_left - R_right| < eps_equal * |scale|`` (0 = never).

    ``scale = mean_return_per_step * H`` (B-Pref's ``mean_return * H / max_ep_len``). Skip and equal
    use the undiscounted returns, the preference the ``gamma``-weighted ones, as in B-Pref.
    (B-Pref's equal margin is ``eps_equal * scale``; ``|scale|`` keeps it a margin when returns are
    negative, as they often are in crowds.)
    """

    name: str
    beta: float = -1.0
    gamma: float = 1.0
    eps_mistake: float = 0.0
    eps_skip: float = 0.0
    eps_equal: float = 0.0

    def __post_init__(self) -> None:
        if not (self.beta == -1.0 or self.beta > 0):
            raise ValueError(f"teacher {self.name!r}: beta={self.beta}: allowed -1 (rational) or > 0")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"teacher {self.name!r}: gamma={self.gamma}: allowed (0, 1]")
        for f in ("eps_mistake", "eps_skip", "eps_equal"):
            if not 0.0 <= getattr(self, f) <= 1.0:
                raise ValueError(f"teacher {self.name!r}: {f}={getattr(self, f)}: allowed [0, 1]")

    def label(
        self,
        r_left: Tensor,
        r_right: Tensor,
        generator: torch.Generator,
        mean_return_per_step: float | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Labels of P pairs of segments from their per-step true rewards.

        Args:
            r_left, r_right: (P, H) true rewards (0 on absorbing steps).
            generator: source of the noisy and mistake draws (two (P,) uniforms, always drawn).
            mean_return_per_step: sets ``scale``; needed only when ``eps_skip`` or ``eps_equal`` > 0.

        Returns:
            pref (P,) float in {0, 0.5, 1} (NaN where skipped) and skipped (P,) bool.
        """
        if r_left.shape != r_right.shape or r_left.ndim != 2:
            raise ValueError(
                f"Teacher.label: expected two (P, H) rewards, got {tuple(r_left.shape)} and {tuple(r_right.shape)}"
            )
        p, h = r_left.shape
        u_noise = torch.rand(p, generator=generator, device=r_left.device, dtype=torch.float64)
        u_mistake = torch.rand(p, generator=generator, device=r_left.device, dtype=torch.float64)
        if (self.eps_skip > 0 or self.eps_equal > 0) and mean_return_per_step is None:
            raise ValueError(f"teacher {self.name!r}: skip / equal rules need mean_return_per_step")
        scale = float(mean_return_per_step or 0.0) * h
        ret_l, ret_r = r_left.sum(-1), r_right.sum(-1)
        if self.eps_skip > 0:
            skipped = torch.maximum(ret_l, ret_r) < self.eps_skip * scale
        else:
            skipped = torch.zeros(p, dtype=torch.bool, device=r_left.device)
        equal = (ret_l - ret_r).abs() < self.eps_equal * abs(scale)

        weights = self.gamma ** torch.arange(h - 1, -1, -1, device=r_left.device, dtype=torch.float64)
        diff = ((r_right - r_left).double() * weights).sum(-1)
        if self.beta > 0:
            right = u_noise < torch.sigmoid(self.beta * diff)
        else:
            right = diff > 0  # ties go left, as B-Pref's 1 * (R_left < R_right)
        right = right ^ (u_mistake < self.eps_mistake)
        pref = right.to(r_left.dtype)
        pref = torch.where(equal, 0.5, pref)
        pref = torch.where(skipped, float("nan"), pref)
        return pref, skipped


TEACHERS: dict[str, Teacher] = {
    "oracle": Teacher("oracle"),
    "mistake": Teacher("mistake", eps_mistake=0.1),
    "noisy": Teacher("noisy", beta=1.0),
    "skip": Teacher("skip", eps_skip=0.1),
    "myopic": Teacher("myopic", gamma=0.9),
    "equal": Teacher("equal", eps_equal=0.1),
}


def make_teacher(spec: str | Mapping[str, Any] | Teacher) -> Teacher:
    """A teacher from a preset name, or a dict ``{"name": ..., field: value}``.

    A dict whose name is a preset starts from that preset and overrides the given fields; any other
    name builds a custom teacher from the fields (defaults: the oracle's).
    """
    if isinstance(spec, Teacher):
        return spec
    if isinstance(spec, str):
        if spec not in TEACHERS:
            raise ValueError(f"teacher={spec!r}: unknown; allowed: {', '.join(TEACHERS)}")
        return TEACHERS[spec]
    fields = {f.name for f in dataclasses.fields(Teacher)}
    spec = dict(spec)
    unknown = sorted(set(spec) - fields)
    if unknown or "name" not in spec:
        raise ValueError(
            f"teacher spec {spec!r}: unknown fields {unknown} or no 'name'; allowed fields: {sorted(fields)}"
        )
    base = TEACHERS.get(spec["name"])
    return dataclasses.replace(base, **spec) if base is not None else Teacher(**spec)


def uniform_queries(ids: Sequence[str], count: int, generator: torch.Generator) -> tuple[list[str], list[str]]:
    """``count`` pairs of distinct ids drawn uniformly (B-Pref ``feed_type`` 0)."""
    n = len(ids)
    if n < 2:
        raise ValueError(f"uniform_queries: need at least 2 segment ids, got {n}")
    left = torch.randint(n, (count,), generator=generator)
    right = (left + torch.randint(1, n, (count,), generator=generator)) % n  # never left itself
    return [ids[i] for i in left.tolist()], [ids[i] for i in right.tolist()]
