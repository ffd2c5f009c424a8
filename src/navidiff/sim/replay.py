"""Real-crowd replay: recorded ETH/UCY pedestrians as humans that never react to the robot.

A scene definition ``envs/replay/<scene>.yaml`` (data, not code) names the recording file(s) under
``env.replay.data_dir``, their time base, a crop region and the robot's start and goal. At env
construction :func:`load_replay` reads the files once, interpolates every track linearly onto the
env grid ``t_k = k * time_step`` and packs the result into dense tables ``(K, N, 2)`` plus a
presence mask ``(K, N)`` on the sim device, so a step is one gather by each env's grid index.
Decisions (time base, slot assignment, episode offsets, robot placement) are in ``docs/replay.md``.
"""
from __future__ import annotations

import functools
import heapq
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from torch import Tensor

from navidiff.sim.config import REPLAY_SCENES, EnvConfig
from navidiff.sim.rng import TAG, uniform
from navidiff.sim.scenarios import CANDIDATES_PER_ROUND, Scene
from navidiff.sim.state import CrowdState

__all__ = ["REPO_ROOT", "SCENE_DIR", "START_CLEAR_S", "ReplayTracks", "SceneDef", "assign_slots", "load_replay",
           "load_scene_def", "read_rows", "resolve"]

REPO_ROOT = Path(__file__).resolve().parents[3]
SCENE_DIR = REPO_ROOT / "envs" / "replay"
_SCENE_KEYS = {"files", "time_base", "frame_step", "region", "robot"}
_ROBOT_KEYS = {"start", "goal", "swap_prob", "jitter"}
_EPS = 1e-9  # s, tolerance when matching recorded times to grid times
START_CLEAR_S = 1.0  # s, the robot start must be clear of the humans present this long after it


@dataclass(frozen=True)
class SceneDef:
    """One replay scene, as read from ``envs/replay/<name>.yaml``.

    Attributes:
        name: scene name (the file stem).
        files: recording files relative to ``env.replay.data_dir``; several files are separate
            recordings (never mixed within one episode).
        time_base: seconds of real time between consecutive rows of one pedestrian.
        frame_step: frame ids between consecutive rows of one pedestrian (checked at load).
        region: ``(x_min, x_max, y_min, y_max)`` crop in metres; samples outside count as absent.
        robot_start, robot_goal: robot start and goal before jitter, m.
        swap_prob: per-episode probability that the robot walks goal -> start instead.
        jitter: per-axis half-widths (m) of the uniform jitter added to start and goal.
    """

    name: str
    files: tuple[str, ...]
    time_base: float
    frame_step: int
    region: tuple[float, float, float, float]
    robot_start: tuple[float, float]
    robot_goal: tuple[float, float]
    swap_prob: float
    jitter: tuple[float, float]


def resolve(path: str | Path) -> Path:
    """An absolute path as is; a relative one against the repository root (not the CWD)."""
    p = Path(path).expanduser()
    return p if p.is_absolute() else (REPO_ROOT / p).resolve()


def _floats(value: Any, n: int, where: str) -> tuple[float, ...]:
    ok = isinstance(value, (list, tuple)) and len(value) == n
    if not ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ValueError(f"{where}={value!r}: expected a list of {n} numbers")
    return tuple(float(v) for v in value)


def load_scene_def(name: str, scene_dir: Path = SCENE_DIR) -> SceneDef:
    """Reads and checks ``<scene_dir>/<name>.yaml``.

    Raises:
        ValueError: unknown scene name, or a malformed field (the message names file and field).
        FileNotFoundError: the scene file is missing (the message names the path).
    """
    if name not in REPLAY_SCENES:
        allowed = ", ".join(repr(s) for s in REPLAY_SCENES)
        raise ValueError(f"env.replay.scene={name!r}: unknown replay scene; allowed: {allowed}")
    path = scene_dir / f"{name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"replay scene definition not found: {path} (env.replay.scene={name!r})")
    raw = yaml.safe_load(path.read_text()) or {}
    robot = raw.get("robot", {})
    if set(raw) != _SCENE_KEYS or not isinstance(robot, dict) or set(robot) != _ROBOT_KEYS:
        raise ValueError(f"{path}: expected keys {sorted(_SCENE_KEYS)} and robot: {sorted(_ROBOT_KEYS)}, "
                         f"got {sorted(raw)} and robot: {sorted(robot) if isinstance(robot, dict) else robot!r}")
    files = raw["files"]
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise ValueError(f"{path}: files={files!r}: expected a non-empty list of paths")
    time_base, frame_step = raw["time_base"], raw["frame_step"]
    if not isinstance(time_base, (int, float)) or isinstance(time_base, bool) or not time_base > 0:
        raise ValueError(f"{path}: time_base={time_base!r}: expected seconds > 0")
    if not isinstance(frame_step, int) or isinstance(frame_step, bool) or frame_step < 1:
        raise ValueError(f"{path}: frame_step={frame_step!r}: expected an integer >= 1")
    region = _floats(raw["region"], 4, f"{path}: region")
    start = _floats(robot["start"], 2, f"{path}: robot.start")
    goal = _floats(robot["goal"], 2, f"{path}: robot.goal")
    jitter = _floats(robot["jitter"], 2, f"{path}: robot.jitter")
    swap = robot["swap_prob"]
    if not isinstance(swap, (int, float)) or isinstance(swap, bool) or not 0.0 <= swap <= 1.0:
        raise ValueError(f"{path}: robot.swap_prob={swap!r}: expected a probability in [0, 1]")
    if not (region[0] < region[1] and region[2] < region[3]) or min(jitter) < 0:
        raise ValueError(f"{path}: need region x_min < x_max, y_min < y_max and jitter >= 0")
    for what, p in (("start", start), ("goal", goal)):
        lo_x, hi_x, lo_y, hi_y = p[0] - jitter[0], p[0] + jitter[0], p[1] - jitter[1], p[1] + jitter[1]
        if not (region[0] <= lo_x and hi_x <= region[1] and region[2] <= lo_y and hi_y <= region[3]):
            raise ValueError(f"{path}: robot.{what}={list(p)} with jitter {list(jitter)} leaves region {list(region)}")
    return SceneDef(name, tuple(files), float(time_base), frame_step, region, start, goal, float(swap), jitter)


@functools.lru_cache(maxsize=16)
def read_rows(path: str) -> np.ndarray:
    """(R, 4) float64 rows ``[frame, ped_id, x, y]`` of one ETH/UCY file (cached, read-only)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"replay data file not found: {p} (set env.replay.data_dir; see docs/replay.md)")
    rows = np.loadtxt(p, dtype=np.float64, ndmin=2)
    if rows.shape[1] != 4 or not np.isfinite(rows).all():
        raise ValueError(f"{p}: expected finite rows of 4 columns [frame, ped_id, x, y], got shape {rows.shape}")
    rows.setflags(write=False)
    return rows


def _grid_tracks(rows: np.ndarray, sdef: SceneDef, dt: float, path: Path) -> tuple[int, list]:
    """Tracks of one recording on the env grid: (K, [(k_first, pos (L, 2), inside (L,), ped_id)])."""
    frames, ids = rows[:, 0], rows[:, 1]
    spf = sdef.time_base / sdef.frame_step  # seconds per frame id
    f0 = frames.min()
    num_steps = int(math.floor((frames.max() - f0) * spf / dt + _EPS)) + 1
    x0, x1, y0, y1 = sdef.region
    tracks = []
    for pid in np.unique(ids):
        r = rows[ids == pid]
        r = r[np.argsort(r[:, 0], kind="stable")]
        gaps = np.diff(r[:, 0])
        if gaps.size and not np.allclose(gaps, sdef.frame_step):
            raise ValueError(f"{path}: pedestrian {pid:g} has rows {np.unique(gaps)} frame ids apart; the scene "
                             f"definition {SCENE_DIR / sdef.name}.yaml says frame_step={sdef.frame_step}")
        tau = (r[:, 0] - f0) * spf
        k0, k1 = int(math.ceil(tau[0] / dt - _EPS)), int(math.floor(tau[-1] / dt + _EPS))
        if k1 < k0:  # a short track between two grid times is never seen
            continue
        t = np.arange(k0, k1 + 1) * dt
        pos = np.stack((np.interp(t, tau, r[:, 2]), np.interp(t, tau, r[:, 3])), axis=-1)
        inside = (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)
        if not inside.any():
            continue
        first, last = int(inside.argmax()), len(inside) - 1 - int(inside[::-1].argmax())
        tracks.append((k0 + first, pos[first:last + 1], inside[first:last + 1], float(pid)))
    return num_steps, tracks


def assign_slots(first: list[int], last: list[int], cap: int | None) -> tuple[list[int], int]:
    """Greedy interval colouring: track i gets the lowest slot free at ``first[i]``.

    A slot released by a track ending at grid index ``e`` is free again from ``e + 2`` on, so a slot
    is empty for at least one step between two people. Without ``cap`` the number of slots is the
    minimum possible (the maximum number of tracks overlapping on ``[first, last + 1]``); with
    ``cap`` a track finding no free slot is dropped whole (first come, first served).

    Returns:
        (slot per track, -1 for dropped ones; number of slots used).
    """
    order = sorted(range(len(first)), key=lambda i: (first[i], i))
    busy: list[tuple[int, int]] = []  # (free again at, slot)
    free: list[int] = []
    slots, used = [-1] * len(first), 0
    for i in order:
        while busy and busy[0][0] <= first[i]:
            heapq.heappush(free, heapq.heappop(busy)[1])
        if free:
            slot = heapq.heappop(free)
        elif cap is None or used < cap:
            slot, used = used, used + 1
        else:
            continue
        slots[i] = slot
        heapq.heappush(busy, (last[i] + 2, slot))
    return slots, used


@dataclass
class ReplayTracks:
    """Pre-interpolated recording(s) of one scene on the env grid; K grid indices, N slots.

    Attributes:
        scene: the scene definition.
        dt: env time step, s.
        pos, vel, goal: (K, N, 2) position, velocity and goal (the track's last position) of the
            person in each slot; zero where absent.
        mask: (K, N) bool presence.
        track: (K, N) int64 index into :attr:`track_names`, -1 where absent.
        last: (K,) int64 last grid index of the recording that contains each index.
        starts: (S,) int64 grid indices where an episode of ``max_steps`` steps may start.
        offsets: global grid index of local time 0 of each recording (one empty index between).
        track_names: ``(file, ped_id)`` per track.
        n_max: slots the scene needs to replay every track; ``dropped``: tracks left out by the cap.
    """

    scene: SceneDef
    dt: float
    pos: Tensor
    vel: Tensor
    goal: Tensor
    mask: Tensor
    track: Tensor
    last: Tensor
    starts: Tensor
    offsets: tuple[int, ...]
    track_names: list[tuple[str, float]]
    n_max: int
    dropped: int

    @property
    def num_slots(self) -> int:
        """Agent slots N (= ``env.num_humans``)."""
        return self.mask.shape[1]

    def at(self, index: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Gathers (pos, vel, goal (B, N, 2), mask (B, N)) at grid indices ``index`` (B,)."""
        return self.pos[index], self.vel[index], self.goal[index], self.mask[index]

    def sample(self, key: Tensor, cfg: EnvConfig, dtype: torch.dtype) -> tuple[Scene, Tensor, Tensor]:
        """Draws one episode start per episode key of ``key`` (k,): (Scene, start index (k,), velocities (k, N, 2)).

        Per round r and env, ``CANDIDATES_PER_ROUND`` candidates are drawn from (key, r): start index
        (uniform over :attr:`starts`), direction swap, start jitter, goal jitter. The first
        candidate whose robot start is at least ``robot.radius + human_radius +
        placement_clearance`` from every human present during the first ``START_CLEAR_S`` seconds
        is kept (at most ``max_placement_rounds`` rounds), so no episode begins with a human
        walking into a robot that has not moved yet.

        Raises:
            ValueError: some env found no clear start (names the scene and the fields).
        """
        dev, c, k = self.pos.device, CANDIDATES_PER_ROUND, key.shape[0]
        f = dict(device=dev, dtype=dtype)
        base = torch.tensor((self.scene.robot_start, self.scene.robot_goal), **f)
        jit = torch.tensor(self.scene.jitter, **f)
        need = cfg.robot.radius + cfg.human_radius + cfg.placement_clearance
        index = torch.zeros(k, dtype=torch.long, device=dev)
        robot = torch.zeros(k, 2, 2, **f)
        pending = torch.ones(k, dtype=torch.bool, device=dev)
        ahead = torch.arange(int(round(START_CLEAR_S / self.dt)) + 1, device=dev)
        n_starts = self.starts.shape[0]
        for r in range(cfg.max_placement_rounds):
            rows = pending.nonzero().squeeze(1)
            p = rows.shape[0]
            if p == 0:
                break
            draw = uniform(key[rows].to(dev), (c, 6), dtype, TAG["replay"], r)
            pick = (draw[..., 5] * n_starts).long().clamp_max(n_starts - 1)
            u = draw[..., :5]
            swap = (u[..., 0] < self.scene.swap_prob)[..., None, None]
            ends = torch.where(swap, base.flip(0), base) + (2.0 * u[..., 1:].reshape(p, c, 2, 2) - 1.0) * jit
            cand = self.starts[pick]
            seen = torch.minimum(cand[..., None] + ahead, self.last[cand][..., None])  # (p, c, J)
            gap = torch.linalg.vector_norm(self.pos[seen] - ends[:, :, None, None, 0], dim=-1)  # (p, c, J, N)
            ok = ((gap >= need) | ~self.mask[seen]).flatten(2).all(-1)
            first = ok.to(torch.int32).argmax(-1)
            found = ok.any(-1)
            done = rows[found]
            arange = torch.arange(p, device=dev)
            index[done] = cand[arange, first][found]
            robot[done] = ends[arange, first][found]
            pending[done] = False
        if bool(pending.any()):
            raise ValueError(
                f"env.replay.scene={self.scene.name!r}: no robot start clear of the recorded humans in "
                f"{int(pending.sum())} of {k} envs after env.max_placement_rounds={cfg.max_placement_rounds} "
                f"rounds (env.robot.radius={cfg.robot.radius}, env.human_radius={cfg.human_radius}, "
                f"env.placement_clearance={cfg.placement_clearance})"
            )
        pos, vel, goal, mask = self.at(index)
        heading = robot[:, 1] - robot[:, 0]
        radius = mask.to(dtype) * cfg.human_radius
        scene = Scene(
            robot_pos=robot[:, 0], robot_goal=robot[:, 1], robot_theta=torch.atan2(heading[:, 1], heading[:, 0]),
            pos=pos, goal=goal, radius=radius, v_pref=mask.to(dtype) * cfg.human_v_pref,
            is_static=torch.zeros_like(mask), mask=mask,
        )
        return scene, index, vel

    def step(self, s: CrowdState, index: Tensor, cfg: EnvConfig) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """One control step of the recorded crowd.

        Args:
            s: the pre-step state; index: (B,) its grid indices.
            cfg: the env config (human radius and v_pref of present humans).

        Returns:
            (next index (B,), step velocity (B, N, 2) moving each pre-step human linearly onto its
            next recorded position (zero if it disappears: checked where it was last seen), the
            post-step crowd fields ``pos, vel, goal, radius, v_pref, mask`` of :class:`CrowdState`).
            Past the end of its recording an env stays at the last index (humans freeze).
        """
        nxt = torch.minimum(index + 1, self.last[index])
        pos, vel, goal, mask = self.at(nxt)
        both = (s.mask & mask).unsqueeze(-1)
        step_vel = torch.where(both, (pos - s.pos) / self.dt, 0.0)
        vel = torch.where((nxt > index).view(-1, 1, 1), vel, 0.0)
        crowd = dict(pos=pos, vel=vel, goal=goal, mask=mask,
                     radius=mask.to(pos.dtype) * cfg.human_radius, v_pref=mask.to(pos.dtype) * cfg.human_v_pref)
        return nxt, step_vel, crowd


def load_replay(
    cfg: EnvConfig, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32,
    scene_dir: Path = SCENE_DIR,
) -> ReplayTracks:
    """Reads ``env.replay.scene``'s recordings and builds the dense tables on ``device``.

    ``env.num_humans`` is the number of slots N: fewer than the scene's ``n_max`` drops tracks
    (with a warning), more leaves slots empty.

    Raises:
        FileNotFoundError: ``env.replay.data_dir`` or a recording file is missing (names the path).
        ValueError: no episode of ``env.time_limit`` fits in any recording, or malformed data.
    """
    sdef = load_scene_def(cfg.replay.scene, scene_dir)
    data_dir = resolve(cfg.replay.data_dir)
    if not data_dir.is_dir():
        raise FileNotFoundError(
            f"replay data folder not found: {data_dir} (env.replay.data_dir={cfg.replay.data_dir!r}; a relative "
            f"path resolves against the repository root {REPO_ROOT})"
        )
    dt, steps = float(cfg.time_step), cfg.max_steps
    first, pieces, names, offsets, lasts, starts, durations = [], [], [], [], [], [], []
    offset = 0
    for name in sdef.files:
        path = data_dir / name
        num, tracks = _grid_tracks(read_rows(str(path)), sdef, dt, path)
        for k, pos, inside, pid in tracks:
            first.append(offset + k)
            pieces.append((pos, inside))
            names.append((name, pid))
        offsets.append(offset)
        lasts.append(np.full(num + 1, offset + num - 1))
        lasts[-1][-1] = offset + num  # the separator index points at itself
        starts.append(np.arange(offset, offset + max(num - steps, 0)))
        durations.append((num - 1) * dt)
        offset += num + 1
    start_index = np.concatenate(starts)
    if start_index.size == 0:
        raise ValueError(
            f"env.time_limit={cfg.time_limit}: longer than every recording of replay scene {sdef.name!r} "
            f"(durations {', '.join(f'{d:.1f}' for d in durations)} s); use a shorter time limit"
        )
    last = [f + len(p) - 1 for f, (p, _) in zip(first, pieces)]
    n_max = assign_slots(first, last, None)[1]
    n = cfg.num_humans
    slots, _ = assign_slots(first, last, n)
    dropped = sum(s < 0 for s in slots)
    if dropped:
        warnings.warn(f"env.num_humans={n} < {n_max} slots needed by replay scene {sdef.name!r}: {dropped} of "
                      f"{len(slots)} tracks dropped (first come, first served); set env.num_humans={n_max}",
                      stacklevel=2)
    pos = np.zeros((offset, n, 2))
    goal, mask = np.zeros_like(pos), np.zeros((offset, n), dtype=bool)
    track = np.full((offset, n), -1, dtype=np.int64)
    vel = np.zeros_like(pos)
    for i, (slot, k0, (p, inside)) in enumerate(zip(slots, first, pieces)):
        if slot < 0:
            continue
        span = slice(k0, k0 + len(p))
        pos[span, slot], mask[span, slot], track[span, slot] = p, inside, i
        goal[span, slot] = p[inside][-1]
        if len(p) > 1:  # backward difference: the motion over the last step; forward at the first
            fd = np.diff(p, axis=0) / dt
            vel[span, slot] = np.concatenate((fd[:1], fd))
    keep = mask[..., None]
    f = dict(device=torch.device(device), dtype=dtype)
    return ReplayTracks(
        scene=sdef, dt=dt,
        pos=torch.as_tensor(np.where(keep, pos, 0.0), **f),
        vel=torch.as_tensor(np.where(keep, vel, 0.0), **f),
        goal=torch.as_tensor(np.where(keep, goal, 0.0), **f),
        mask=torch.as_tensor(mask, device=f["device"]),
        track=torch.as_tensor(np.where(mask, track, -1), device=f["device"]),
        last=torch.as_tensor(np.concatenate(lasts), device=f["device"]),
        starts=torch.as_tensor(start_index, device=f["device"]),
        offsets=tuple(offsets), track_names=names, n_max=n_max, dropped=dropped,
    )
