"""Preference compliance (navidiff.eval.compliance) on hand-built trajectories, and through summarize / a rollout."""
from __future__ import annotations

import math

import pytest
import torch

from navidiff.eval.compliance import compliance, human_gap, pass_sides
from navidiff.eval.metrics import per_episode, summarize

DT, RHO, R_H = 0.25, 0.3, 0.3


def crowd_record(paths, humans, prefs, *, mask=None, static=None, v_pref=1.0, pad=2, garbage=5.0):
    """Episodes of a robot on ``paths`` (each S+1 points) among humans at fixed positions ``humans`` (N, 2)
    (or per state (S+1, N, 2) per episode); after each episode's end ``garbage`` fills every per-step field."""
    t_max = max(len(p) - 1 for p in paths) + pad
    b, n = len(paths), len(humans[0])
    robot = torch.full((b, t_max + 1, 2), garbage, dtype=torch.float64)
    agents = torch.full((b, t_max + 1, n, 2), garbage, dtype=torch.float64)
    vel = torch.full((b, t_max, 2), garbage, dtype=torch.float64)
    alive = torch.zeros(b, t_max, dtype=torch.bool)
    mask_t = torch.ones(b, t_max + 1, n, dtype=torch.bool) if mask is None else mask
    for i, path in enumerate(paths):
        p = torch.as_tensor(path, dtype=torch.float64)
        s = p.shape[0] - 1
        robot[i, : s + 1] = p
        h = torch.as_tensor(humans[i], dtype=torch.float64)
        agents[i, : s + 1] = h if h.dim() == 3 else h.expand(s + 1, n, 2)
        vel[i, :s] = (p[1:] - p[:-1]) / DT
        alive[i, :s] = True
    return {
        "robot": robot, "agents": agents, "robot_vel": vel, "alive": alive,
        "agent_mask_t": mask_t, "agent_mask": mask_t[:, -1],
        "agent_is_static": torch.zeros(b, n, dtype=torch.bool) if static is None else static,
        "agent_radius": torch.full((b, n), R_H, dtype=torch.float64),
        "robot_radius": torch.full((b,), RHO, dtype=torch.float64),
        "v_pref": torch.full((b,), v_pref, dtype=torch.float64),
        "preference": torch.as_tensor(prefs, dtype=torch.float64),
        "start": robot[:, 0].clone(), "goal": torch.stack([torch.as_tensor(p[-1], dtype=torch.float64) for p in paths]),
        "event": torch.ones(b, dtype=torch.long), "d_min_t": torch.ones(b, t_max, dtype=torch.float64),
        "reward": torch.zeros(b, t_max, dtype=torch.float64), "dt": DT,
    }


def straight(x1: float = 4.0, steps: int = 16):
    return [[x1 * k / steps, 0.0] for k in range(steps + 1)]  # 0.25 m a step: 1 m/s at dt 0.25


def test_distance_compliance_and_shortfall_by_hand() -> None:
    # human at (2, 1): gap at robot x is sqrt((x-2)^2 + 1) - 0.6; states after the steps x = 0.25 .. 4
    rec = crowd_record([straight()], [[[2.0, 1.0]]], [[0.5, 0, 1.0]])
    gap = human_gap(rec)[0, :16]
    xs = torch.arange(1, 17, dtype=torch.float64) * 0.25
    torch.testing.assert_close(gap, torch.sqrt((xs - 2) ** 2 + 1) - 0.6)
    out = compliance(rec)
    # gap >= 0.5 needs |x - 2| >= sqrt(0.21) = 0.458: violated at x = 1.75, 2.0, 2.25 only
    assert float(out["distance_compliance"][0]) == pytest.approx(13 / 16, abs=1e-12)
    short = (0.5 - 0.4) + 2 * (0.5 - (math.sqrt(1.0625) - 0.6))
    assert float(out["distance_shortfall"][0]) == pytest.approx(short / 16, abs=1e-12)
    assert float(out["min_human_gap"][0]) == pytest.approx(0.4, abs=1e-12)
    loose = compliance(crowd_record([straight()], [[[2.0, 1.0]]], [[0.39, 0, 1.0]]))  # below the 0.4 minimum
    assert float(loose["distance_compliance"][0]) == 1.0 and float(loose["distance_shortfall"][0]) == 0.0


def test_pass_side_left_right_none_and_far() -> None:
    paths = [straight()] * 4
    humans = [[[2.0, 1.0]], [[2.0, 1.0]], [[2.0, 1.0]], [[2.0, -1.0]]]
    rec = crowd_record(paths, humans, [[0.25, 1, 1.0], [0.25, -1, 1.0], [0.25, 0, 1.0], [0.25, 1, 1.0]])
    passed, side = pass_sides(rec)
    # one pass, on the step 1.75 -> 2.0 (ahead 0.25 -> 0, centre distance 1 < 1.5)
    assert passed[0].nonzero().tolist() == [[7, 0]]
    assert int(side[0, 7, 0]) == 1 and int(side[3, 7, 0]) == -1  # human on the left: the robot passes on the right
    out = compliance(rec)
    assert out["passes"].tolist() == [1, 1, 1, 1] and out["passes_on_side"].tolist() == [1, 0, 0, 0]
    assert out["side_compliance"][0] == 1.0 and out["side_compliance"][1] == 0.0 and out["side_compliance"][3] == 0.0
    assert math.isnan(float(out["side_compliance"][2]))  # no side requested
    far = compliance(crowd_record([straight()], [[[2.0, 1.6]]], [[0.25, 1, 1.0]]))  # centre 1.6 > 1.5 at the crossing
    assert int(far["passes"][0]) == 0 and math.isnan(float(far["side_compliance"][0]))


def test_no_human_static_obstacles_and_appearing_humans_are_not_people_passed() -> None:
    none = crowd_record([straight()], [[[2.0, 1.0]]], [[0.5, 1, 1.0]], mask=torch.zeros(1, 19, 1, dtype=torch.bool))
    out = compliance(none)
    for k in ("distance_compliance", "distance_shortfall", "min_human_gap", "side_compliance"):
        assert math.isnan(float(out[k][0])), k
    assert int(out["passes"][0]) == 0 and float(out["speed_error"][0]) == pytest.approx(0.0, abs=1e-12)
    wall = compliance(crowd_record([straight()], [[[2.0, 1.0]]], [[0.5, 1, 1.0]], static=torch.ones(1, 1, dtype=torch.bool)))
    assert math.isnan(float(wall["min_human_gap"][0])) and int(wall["passes"][0]) == 0
    mask = torch.ones(1, 19, 1, dtype=torch.bool)
    mask[0, :8] = False  # the human appears at state 8, already abeam: no crossing seen
    late = compliance(crowd_record([straight()], [[[2.0, 1.0]]], [[0.5, 1, 1.0]], mask=mask))
    assert int(late["passes"][0]) == 0
    assert float(late["distance_compliance"][0]) == pytest.approx(7 / 9, abs=1e-12)  # states 8..16: x=2, 2.25 short


def test_speed_ratio_over_moving_steps_only() -> None:
    path = [[0.0, 0.0]] * 5 + [[0.125 * k, 0.0] for k in range(1, 9)]  # 4 still steps, then 0.5 m/s for 8 steps
    rec = crowd_record([path, straight()], [[[9.0, 9.0]], [[9.0, 9.0]]], [[0.25, 0, 0.6], [0.25, 0, 0.6]], v_pref=1.0)
    out = compliance(rec)
    assert float(out["speed_ratio"][0]) == pytest.approx(0.5, abs=1e-12)  # the still steps do not count
    assert float(out["speed_error"][0]) == pytest.approx(0.1, abs=1e-12)
    assert float(out["speed_ratio"][1]) == pytest.approx(1.0, abs=1e-12)
    assert float(out["speed_error"][1]) == pytest.approx(0.4, abs=1e-12)


def test_per_episode_and_summarize_carry_compliance_with_intervals() -> None:
    rec = crowd_record([straight(), straight()], [[[2.0, 1.0]], [[2.0, -1.0]]], [[0.5, 1, 1.0], [0.5, 1, 0.8]])
    ep = per_episode(rec)
    assert ep["passes"].tolist() == [1, 1] and ep["side_compliance"].tolist() == [1.0, 0.0]
    s = summarize(rec, bootstrap=200)
    assert s["passes"] == 2 and s["side_compliance"] == pytest.approx(0.5) and s["side_compliance_pooled"] == pytest.approx(0.5)
    assert s["speed_error"] == pytest.approx(0.1, abs=1e-12) and s["distance_compliance"] == pytest.approx(13 / 16)
    assert s["side_compliance_ci"] == [0.0, 1.0] and s["side_compliance_n"] == 2
    no_pref = {k: v for k, v in rec.items() if k != "preference"}
    assert "speed_error" not in summarize(no_pref, bootstrap=10) and "passes" not in per_episode(no_pref)


def test_rollout_record_holds_the_episode_preference() -> None:
    from navidiff.envs import make_env, make_env_config
    from navidiff.eval.rollout import rollout_events
    from navidiff.policies.factory import make_policy

    cfg = make_env_config(["env=tiny", "env.num_humans=3", "env.preference.social_distance_range=[0.2,0.6]",
                           "env.preference.sides=[-1,1]", "env.preference.speed_fraction_range=[0.6,1.0]"])
    env = make_env(cfg, transforms=False)
    reset_pref = env.reset()["preference"].clone()
    env = make_env(cfg, transforms=False)  # the same seed: the same draws
    rec = rollout_events(env, make_policy({"name": "linear"}, cfg), max_steps=20)
    torch.testing.assert_close(rec["preference"], reset_pref)
    assert float(rec["preference"][:, 0].min()) >= 0.2 and float(rec["preference"][:, 2].max()) <= 1.0
    s = summarize(rec, bootstrap=20)
    assert {"distance_compliance", "speed_error", "side_compliance", "passes"} <= set(s)
    ep = per_episode(rec)
    moving = ep["speed_ratio"][~torch.isnan(ep["speed_ratio"])]
    assert bool(((moving > 0) & (moving <= 1.0 + 1e-6)).all())  # the linear robot never exceeds v_pref


@pytest.mark.parametrize("side,wrong_steps", [(1.0, 0), (-1.0, 4)])
def test_preference_cost_by_hand_and_equal_to_the_teachers_terms(side: float, wrong_steps: int) -> None:
    """1 m/s past a human at (2, 1), asked for 0.5 m, half speed and a side: per pre-step state x = 0.25 t the cost
    is 10 max(0, 0.5 - gap) + |1 - 0.5| + 1 per wrong-side pass (the human on the robot's left is wrong for
    side -1 while within 1.5 m and ahead: x = 1.0 .. 1.75); the mean over the 16 steps."""
    from navidiff.eval.compliance import preference_cost

    rec = crowd_record([straight()], [[[2.0, 1.0]]], [[0.5, side, 0.5]])
    xs = torch.arange(16, dtype=torch.float64) * 0.25
    dist = (0.5 - (torch.sqrt((xs - 2) ** 2 + 1) - 0.6)).clamp_min(0.0)
    want = float((10 * dist + 0.5).mean()) + wrong_steps / 16
    assert float(preference_cost(rec)[0]) == pytest.approx(want, abs=1e-9)
    assert float(compliance(rec)["preference_cost"][0]) == pytest.approx(want, abs=1e-9)
    s = summarize(per_episode(rec), bootstrap=10)
    assert s["preference_cost"] == pytest.approx(want, abs=1e-9) and s["preference_cost_n"] == 1
