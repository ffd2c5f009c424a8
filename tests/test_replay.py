"""Real-crowd replay against the raw ETH/UCY files: positions, presence, time base, episodes, errors."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import shared_data_path, first_keys
from navidiff import keys
from navidiff.envs import CrowdNavEnv
from navidiff.envs.factory import make_env, make_env_config, to_env_config
from navidiff.policies import make_linear_policy
from navidiff.sim.config import EnvConfig, ReplayConfig, RobotConfig
from navidiff.sim.core import CrowdSim
from navidiff.sim.replay import REPO_ROOT, SCENE_DIR, assign_slots, load_replay, load_scene_def

N_MAX = {"zara1": 20, "zara2": 20, "hotel": 18, "eth": 27, "univ": 75}


def replay_cfg(scene: str = "zara1", **fields: object) -> EnvConfig:
    """The composed conf/env/replay_<scene>.yaml, with field overrides."""
    cfg = to_env_config(make_env_config([f"env=replay_{scene}"]))
    return dataclasses.replace(cfg, **fields)


def raw(scene: str, i: int = 0) -> tuple[str, np.ndarray]:
    """(file name, rows [frame, ped, x, y]) of recording ``i`` of ``scene``."""
    name = load_scene_def(scene).files[i]
    return name, np.loadtxt(shared_data_path("ethucy", name))


def slot_of(tracks, index: int, name: str, ped: float) -> int:
    """Slot holding pedestrian ``ped`` of ``name`` at grid index ``index`` (-1 if absent)."""
    ids = tracks.track[index].tolist()
    hits = [s for s, t in enumerate(ids) if t >= 0 and tracks.track_names[t] == (name, ped)]
    return hits[0] if hits else -1


@pytest.mark.parametrize("dtype, tol", [(torch.float32, 1e-5), (torch.float64, 1e-9)])
def test_positions_equal_recorded_rows_at_recorded_times(dtype: torch.dtype, tol: float) -> None:
    # zara1: 0.04 s per frame id; grid (0.25 s) and rows (0.4 s) coincide every 2 s = 50 frame ids
    tracks = load_replay(replay_cfg("zara1"), dtype=dtype)
    name, rows = raw("zara1")
    f0 = rows[:, 0].min()
    picked = rows[(rows[:, 0] - f0) % 50 == 0]
    assert len(picked) > 900
    for frame, ped, x, y in picked:
        k = int(round((frame - f0) * 0.04 / 0.25))
        slot = slot_of(tracks, k, name, ped)
        assert slot >= 0, (frame, ped)
        assert bool(tracks.mask[k, slot])
        got = tracks.pos[k, slot].double()
        assert torch.allclose(got, torch.tensor([x, y], dtype=torch.float64), atol=tol, rtol=0), (frame, ped)


def test_linear_interpolation_between_two_rows_is_exact() -> None:
    tracks = load_replay(replay_cfg("zara1"), dtype=torch.float64)
    name, rows = raw("zara1")
    r = rows[rows[:, 1] == 1.0]
    (f_a, _, xa, ya), (f_b, _, xb, yb) = r[0], r[1]  # frames 0 and 10: t = 0 s and 0.4 s
    assert (f_a, f_b) == (0.0, 10.0)
    for k, t in ((1, 0.25), (0, 0.0)):  # 0.25 s lies between the two rows; 0 s is the first row
        w = t / 0.4
        want = torch.tensor([xa + w * (xb - xa), ya + w * (yb - ya)], dtype=torch.float64)
        slot = slot_of(tracks, k, name, 1.0)
        assert torch.allclose(tracks.pos[k, slot], want, atol=1e-12, rtol=0)
    # the track's velocity is its finite difference on the env grid
    slot = slot_of(tracks, 1, name, 1.0)
    step = (tracks.pos[1, slot] - tracks.pos[0, slot]) / 0.25
    assert torch.allclose(tracks.vel[1, slot], step, atol=1e-12) and torch.allclose(tracks.vel[0, slot], step)


@pytest.mark.parametrize("scene", ["zara1", "hotel"])
def test_presence_matches_recording(scene: str) -> None:
    tracks = load_replay(replay_cfg(scene))
    name, rows = raw(scene)
    spf = 0.4 / 10
    f0 = rows[:, 0].min()
    peds = np.unique(rows[:, 1])
    first = np.array([rows[rows[:, 1] == p, 0].min() for p in peds]) - f0
    last = np.array([rows[rows[:, 1] == p, 0].max() for p in peds]) - f0
    k = np.arange(tracks.offsets[0], tracks.mask.shape[0] - 1)
    t = k * 0.25
    want = (first[None] * spf <= t[:, None] + 1e-9) & (t[:, None] - 1e-9 <= last[None] * spf)  # (K, P)
    got = np.zeros_like(want)
    col = {p: j for j, p in enumerate(peds)}
    track = tracks.track.numpy()
    for kk in range(len(k)):
        for tid in track[kk][track[kk] >= 0]:
            got[kk, col[tracks.track_names[tid][1]]] = True
    np.testing.assert_array_equal(got, want)
    assert (tracks.mask.numpy() == (track >= 0)).all()
    assert int(tracks.mask.sum(1).max()) == N_MAX[scene] == tracks.n_max == tracks.num_slots
    # padded slots change over time; a slot passes to another person only after >= 1 empty step
    assert (tracks.mask[1:] != tracks.mask[:-1]).any()
    assert not ((track[1:] >= 0) & (track[:-1] >= 0) & (track[1:] != track[:-1])).any()


def test_env_state_follows_the_tables_and_the_raw_rows() -> None:
    cfg = replay_cfg("zara1")
    sim = CrowdSim(cfg, batch_size=6)
    key = first_keys(3, 6)
    sim.reset(key)
    name, rows = raw("zara1")
    tr = sim.replay
    start = sim.replay_index.clone()
    for step in range(12):
        idx = sim.replay_index
        assert torch.equal(idx, start + step)
        pos, vel, _, mask = tr.at(idx)
        s = sim.state
        assert torch.equal(s.pos, pos) and torch.equal(s.mask, mask) and torch.equal(s.vel, vel)
        assert torch.equal(s.radius, mask.float() * 0.3) and not s.is_static.any()
        for b in range(6):
            t = int(idx[b]) * 0.25
            if abs(t / 2.0 - round(t / 2.0)) < 1e-9:  # a recorded time: compare with the raw rows
                here = rows[rows[:, 0] == round(t / 0.04)]
                got = s.pos[b, s.mask[b]].double()
                assert got.shape[0] == len(here)
                for _, ped, x, y in here:
                    assert torch.isclose(got, torch.tensor([x, y], dtype=torch.float64), atol=1e-5).all(-1).any()
        sim.step(torch.zeros(6, 2), key)


def test_humans_ignore_the_robot() -> None:
    cfg = replay_cfg("zara1")
    still, driven = CrowdSim(cfg, 8), CrowdSim(cfg, 8)
    g1 = g2 = first_keys(0, 8)
    still.reset(g1)
    driven.reset(g2)
    hits = torch.zeros(8, dtype=torch.bool)
    for _ in range(60):
        s = driven.state
        d = torch.where(s.mask[..., None], s.pos - s.robot_pos[:, None], torch.inf).norm(dim=-1)
        target = s.pos[torch.arange(8), d.argmin(-1)]  # drive into the nearest present human
        toward = torch.where(s.mask.any(-1, keepdim=True), target - s.robot_pos, 0.0)
        res = driven.step(toward / toward.norm(dim=-1, keepdim=True).clamp_min(1e-6), g2)
        still.step(torch.zeros(8, 2), g1)
        hits |= res.event == keys.EVENT_COLLISION
        for field in ("pos", "vel", "mask", "goal"):
            assert torch.equal(getattr(still.state, field), getattr(driven.state, field)), field
    assert hits.sum() >= 4  # the robot did reach people, who walked on as recorded


def test_eth_time_base(tmp_path: Path) -> None:
    tracks = load_replay(replay_cfg("eth"))
    assert load_scene_def("eth").files == ("eth/biwi_eth_orig_obsmat.txt",)
    speed = tracks.vel.norm(dim=-1)[tracks.mask].mean().item()
    assert abs(speed - 1.38) < 0.03, speed  # data README: 1.38 m/s; 2.29 if the time base were wrong
    # the same through episodes of the env
    env = CrowdNavEnv(replay_cfg("eth"), batch_size=16, seed=0)
    td = env.rollout(100, lambda td: td.set(keys.ACTION, torch.zeros(16, 2)), break_when_any_done=False)
    m = td["next", keys.AGENT_MASK]
    ep_speed = td["next", keys.AGENTS][..., 2:4].norm(dim=-1)[m].mean().item()
    assert 1.2 < ep_speed < 1.6, ep_speed
    # the Social-GAN file needs 10/15 s per row; read at 0.4 s its walkers are 5/3 too fast
    text = (SCENE_DIR / "eth.yaml").read_text().replace("biwi_eth_orig_obsmat.txt", "biwi_eth.txt")
    text = text.replace("frame_step: 6", "frame_step: 10")
    for base, want in ((0.4, 2.29), (2.0 / 3.0, 1.38)):
        (tmp_path / "eth.yaml").write_text(text.replace("time_base: 0.4", f"time_base: {base}"))
        t2 = load_replay(replay_cfg("eth"), scene_dir=tmp_path)
        assert abs(t2.vel.norm(dim=-1)[t2.mask].mean().item() - want) < 0.05, base


@pytest.mark.parametrize("scene", ["zara1", "hotel"])
def test_straight_line_robot_full_episodes(scene: str) -> None:
    batch = 32
    cfg = replay_cfg(scene)
    env = CrowdNavEnv(cfg, batch_size=batch, seed=0)
    check_env_specs(env)
    td = env.rollout(cfg.max_steps, make_linear_policy(cfg.time_step), break_when_any_done=False)
    event = td["next", keys.EVENT]
    assert td["d_min"][:, 0].min() >= cfg.placement_clearance - 1e-6  # starts clear of everyone
    ended = event > 0
    assert ended.any(1).all()  # every env reached an event within the time limit
    first = event[torch.arange(batch), ended.float().argmax(1)]
    counts = torch.bincount(first, minlength=4)
    assert counts[keys.EVENT_SUCCESS] > 0 and counts[keys.EVENT_COLLISION] > 0, counts
    # robots start and end near the scene's two ends, within the jitter
    sdef = load_scene_def(scene)
    ends = torch.tensor((sdef.robot_start, sdef.robot_goal))
    start = td[keys.ROBOT_STATE][:, 0, 0:2]
    near = (start[:, None] - ends[None]).abs() <= torch.tensor(sdef.jitter) + 1e-5
    assert near.all(-1).any(-1).all()
    assert (td[keys.AGENT_MASK][:, 1:] != td[keys.AGENT_MASK][:, :-1]).any()  # people come and go
    # the transformed env (robot-centric frame + history) is spec-conformant too
    check_env_specs(make_env(make_env_config([f"env=replay_{scene}", "batch_size=4"])))


def test_partial_reset_keeps_other_envs() -> None:
    sim = CrowdSim(replay_cfg("hotel"), 6)
    key = first_keys(1, 6)
    sim.reset(key)
    for _ in range(3):
        sim.step(torch.zeros(6, 2), key)
    before, idx = sim.state.clone(), sim.replay_index.clone()
    flag = torch.tensor([True, False, False, True, False, False])
    sim.reset(first_keys(1, 6, episode=1)[flag], flag)
    assert torch.equal(sim.replay_index[~flag], idx[~flag])
    assert torch.equal(sim.state.pos[~flag], before.pos[~flag])
    assert (sim.state.step_count[flag] == 0).all() and (sim.replay_index[flag] != idx[flag]).all()
    assert torch.equal(sim.state.pos[flag], sim.replay.pos[sim.replay_index[flag]])


def test_slot_rule_and_cap() -> None:
    assert assign_slots([0, 3], [2, 5], None) == ([0, 1], 2)  # no empty step in between: new slot
    assert assign_slots([0, 4], [2, 5], None) == ([0, 0], 1)
    assert assign_slots([0, 0, 1], [5, 5, 5], 2) == ([0, 1, -1], 2)  # over the cap: dropped whole
    with pytest.warns(UserWarning, match=r"env.num_humans=10 < 20 .*zara1"):
        tracks = load_replay(replay_cfg("zara1", num_humans=10))
    assert tracks.dropped > 0 and tracks.num_slots == 10 and int(tracks.mask.sum(1).max()) == 10
    assert load_replay(replay_cfg("zara1", num_humans=25)).mask[:, 20:].sum() == 0


def test_every_scene_loads_with_its_slot_count() -> None:
    for scene, n in N_MAX.items():
        cfg = replay_cfg(scene)
        assert cfg.num_humans == n and cfg.human_policy == "replay"
        tracks = load_replay(cfg)
        assert tracks.n_max == n and tracks.dropped == 0
        assert (tracks.starts + cfg.max_steps <= tracks.last[tracks.starts]).all()  # episodes fit


def test_relative_data_dir_resolves_against_the_repo(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    assert load_replay(replay_cfg("hotel")).num_slots == 18


@pytest.mark.parametrize("data_dir", ["/nonexistent/ethucy", "no/such/folder"])
def test_missing_data_path_names_the_path(data_dir: str) -> None:
    cfg = replay_cfg("zara1", replay=ReplayConfig(scene="zara1", data_dir=data_dir))
    want = data_dir if data_dir.startswith("/") else str(REPO_ROOT / data_dir)
    with pytest.raises(FileNotFoundError, match="replay data folder not found: " + want):
        CrowdNavEnv(cfg)


def test_missing_data_file_names_the_path(tmp_path: Path) -> None:
    cfg = replay_cfg("zara2", replay=ReplayConfig(scene="zara2", data_dir=str(tmp_path)))
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "zara2" / "crowds_zara02.txt")):
        load_replay(cfg)


def test_bad_replay_configs_name_field_and_allowed_values() -> None:
    with pytest.raises(ValueError) as err:
        to_env_config(make_env_config(["env=replay_zara1", "env.replay.scene=zara3"]))
    assert "env.replay.scene='zara3'" in str(err.value)
    assert "'eth', 'hotel', 'univ', 'zara1', 'zara2'" in str(err.value)
    for fields, fragment in (
        (dict(num_static=1), "env.num_static=1"),
        (dict(robot=RobotConfig(visible=True)), "env.robot.visible=True"),
        (dict(randomize_attributes=True), "env.randomize_attributes=True"),
    ):
        with pytest.raises(ValueError, match=fragment):
            replay_cfg("zara1", **fields).validate()
    with pytest.raises(ValueError, match=r"env.time_limit=300.0: longer than every recording"):
        load_replay(replay_cfg("univ", time_limit=300.0))
