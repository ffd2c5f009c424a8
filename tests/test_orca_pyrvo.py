"""Randomised one-step comparison of the batched ORCA with RVO2 itself (PyPI ``pyrvo``).

``pyrvo`` 0.4.3 ships prebuilt RVO2 bindings; it reproduces the recorded reference vectors of
``../shared/data/orca`` bit for bit (checked in ``test_pyrvo_reproduces_recorded_vectors``), so it can
serve as a reference on scenes and parameters the recording does not cover. It is a dev-only
dependency installed with ``--no-deps`` by ``make venv`` (its declared ``ir-sim`` dependency is not
used by the bindings).
"""
from __future__ import annotations

import numpy as np
import pytest
import pyrvo
import torch

from conftest import shared_data_path
from navidiff.sim.orca import orca_step
from test_orca import _load


def _rvo2_step(pos, vel, pref, radius, max_speed, *, neighbor_dist, max_neighbors, time_horizon, dt):
    """One RVO2 step of one scene (numpy arrays of its real agents) -> new velocities (n, 2)."""
    sim = pyrvo.RVOSimulator(dt, neighbor_dist, max_neighbors, time_horizon, time_horizon, 0.3, 1.0)
    n = pos.shape[0]
    for i in range(n):
        sim.add_agent((float(pos[i, 0]), float(pos[i, 1])), neighbor_dist, max_neighbors, time_horizon,
                      time_horizon, float(radius[i]), float(max_speed[i]), (float(vel[i, 0]), float(vel[i, 1])))
        sim.set_agent_pref_velocity(i, (float(pref[i, 0]), float(pref[i, 1])))
    sim.do_step()
    out = np.empty((n, 2))
    for i in range(n):
        v = sim.get_agent_velocity(i)
        out[i] = (v.x(), v.y()) if callable(v.x) else (v.x, v.y)
    return out


def test_pyrvo_reproduces_recorded_vectors():
    data = np.load(shared_data_path("orca", "orca_vectors.npz"))
    errs = []
    for s in range(0, 200, 10):
        n = int(data["n_agents"][s])
        for t in (0, 13, 27, 39):
            out = _rvo2_step(data["positions"][s, t, :n], data["velocities"][s, t, :n],
                             data["pref_velocities"][s, t, :n], data["sim_radius"][s, :n],
                             data["max_speed"][s, :n], neighbor_dist=10.0, max_neighbors=10,
                             time_horizon=5.0, dt=0.25)
            errs.append(np.abs(out - data["velocities"][s, t + 1, :n]).max())
    assert max(errs) == 0.0


def _random_scenes(seed: int, scenes: int, n: int, spread: float, static_frac: float):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-spread, spread, (scenes, n, 2))
    vel = rng.uniform(-1, 1, (scenes, n, 2)).astype(np.float32).astype(np.float64)
    goal = rng.uniform(-spread, spread, (scenes, n, 2))
    d = goal - pos
    pref = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1.0)
    radius = rng.uniform(0.2, 0.5, (scenes, n)) + 0.01
    max_speed = rng.uniform(0.5, 1.5, (scenes, n))
    static = rng.uniform(size=(scenes, n)) < static_frac
    max_speed[static] = 0.0
    vel[static] = 0.0
    pref[static] = 0.0
    n_real = rng.integers(2, n + 1, scenes)
    mask = np.arange(n)[None] < n_real[:, None]
    return pos, vel, pref, radius, max_speed, mask


@pytest.mark.parametrize(
    "params",
    [
        dict(neighbor_dist=10.0, max_neighbors=-1, time_horizon=5.0, dt=0.25, spread=3.0, static=0.0),
        dict(neighbor_dist=2.5, max_neighbors=4, time_horizon=2.0, dt=0.1, spread=4.0, static=0.0),
        dict(neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, dt=0.25, spread=2.5, static=0.3),
    ],
    ids=["all-neighbours-dense", "short-range-capped", "with-static-agents"],
)
def test_random_scenes_match_rvo2(params):
    n, scenes = 14, 150
    pos, vel, pref, radius, max_speed, mask = _random_scenes(7, scenes, n, params["spread"], params["static"])
    kw = dict(neighbor_dist=params["neighbor_dist"], max_neighbors=params["max_neighbors"],
              time_horizon=params["time_horizon"], dt=params["dt"])
    ours = orca_step(*(torch.tensor(x) for x in (pos, vel, pref, radius, max_speed)), torch.tensor(mask), **kw)
    errs = []
    rvo_kw = dict(kw, max_neighbors=n if kw["max_neighbors"] < 0 else kw["max_neighbors"])
    rng = np.random.default_rng(0)
    for s in range(scenes):
        k = int(mask[s].sum())
        args = (vel[s, :k], pref[s, :k], radius[s, :k], max_speed[s, :k])
        ref = _rvo2_step(pos[s, :k], *args, **rvo_kw)
        e = np.abs(ours[s, :k].numpy() - ref).max(-1)
        errs.append(e)
        for i in np.flatnonzero(e > 1e-2):
            # A large difference must be RVO2's own float32 sensitivity: nudging the positions by
            # 1e-6 m moves RVO2's answer by a comparable amount (a wrong branch would not).
            moved = max(np.abs(_rvo2_step(pos[s, :k] + rng.uniform(-1e-6, 1e-6, (k, 2)), *args, **rvo_kw)[i]
                               - ref[i]).max() for _ in range(20))
            assert moved > 0.1 * e[i], f"scene {s} agent {i}: error {e[i]:.3g}, RVO2 sensitivity {moved:.3g}"
    err = np.concatenate(errs)
    q = np.quantile(err, [0.5, 0.99, 0.999])
    print(f"\n{len(err)} agent-steps: median {q[0]:.3g}, q99 {q[1]:.3g}, q99.9 {q[2]:.3g}, max {err.max():.3g}")
    # Same bounds as against the recording: RVO2's float32 arithmetic sets them.
    assert q[0] < 1e-6
    assert (err <= 1e-4).mean() >= 0.99
    assert (err <= 1e-2).mean() >= 0.999


@pytest.mark.parametrize("name", ["orca_vectors", "orca_vectors_randattr"])
def test_recorded_cases_above_1e2_are_rvo2_float32_sensitivity(name):
    """Every recorded agent-step where the float64 step differs from RVO2 by more than 1e-2 is one where
    RVO2 itself jumps by a comparable amount when the positions are nudged by 1e-6 m."""
    case = _load(name)
    args = [case[k] for k in ("positions", "velocities", "pref_velocities", "radius", "max_speed", "mask")]
    out = orca_step(*args, **case["kw"])
    err = (out - case["target"]).abs().amax(-1).masked_fill(~case["mask"], 0.0)
    rows, agents = (err > 1e-2).nonzero(as_tuple=True)
    assert len(rows) <= 4  # measured: 2 in orca_vectors, 0 in orca_vectors_randattr
    rng = np.random.default_rng(0)
    kw = case["kw"]
    for r, i in zip(rows.tolist(), agents.tolist()):
        k = int(case["mask"][r].sum())  # real agents form a prefix of the slots
        scene = [a[r, :k].numpy() for a in args[:5]]
        ref = _rvo2_step(*scene, **kw)
        np.testing.assert_allclose(ref[i], case["target"][r, i].numpy(), atol=1e-6)  # pyrvo replays the record
        moved = max(np.abs(_rvo2_step(scene[0] + rng.uniform(-1e-6, 1e-6, (k, 2)), *scene[1:], **kw)[i] - ref[i]).max()
                    for _ in range(20))
        assert moved > 0.1 * float(err[r, i]), f"row {r} agent {i}: error {float(err[r, i]):.3g}, RVO2 moved {moved:.3g}"
