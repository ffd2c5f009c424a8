"""Drift detector: the ORCA and social-force robots on 100 fixed test episodes give the recorded outcomes.

The counts were recorded on 2026-12-20 (torch 2.13.0+cpu, numba 0.68.1; re-recorded when scenes became
functions of their episode keys, navidiff.sim.rng) with the default config
(env=navistar, `eval.test_preference` aside: this calls `evaluate_setting` directly). Any change to the
simulator, the scenes, the test seeds, ORCA, social force or the robots' policies that changes one
episode's outcome changes a count. float64 runs agree between the ORCA backends; in float32 the two
backends round differently and the chaotic crowd amplifies it (social force at 10 humans: 83 vs 82
successes before 2026-12-20), so float32 is pinned for the default backend only. If a change is intended, rerun
`_outcomes` and record the new counts with the reason in the commit message.
"""
from __future__ import annotations

import pytest

from navidiff.envs import make_env_config
from navidiff.envs.factory import to_env_config
from navidiff.eval.evaluate import evaluate_setting
from navidiff.policies import make_policy

pytestmark = pytest.mark.usefixtures("one_thread")

# (dtype, policy) -> {humans: (successes, collisions, timeouts)} over 100 test episodes
RECORDED = {
    ("float32", "orca"): {5: (68, 32, 0), 10: (37, 63, 0)},
    ("float32", "social_force"): {5: (86, 14, 0), 10: (84, 16, 0)},
    ("float64", "orca"): {5: (62, 38, 0), 10: (41, 59, 0)},
    ("float64", "social_force"): {5: (89, 11, 0), 10: (79, 21, 0)},
}


def _outcomes(policy: str, dtype: str, backend: str = "auto",
              margin: float | None = 0.0) -> dict[int, tuple[int, int, int]]:
    # ORCA with CrowdNav's robot margin (safety_space 0): the counts move with any change (with NaviSTAR's
    # default margin it succeeds in ~every episode, a weak drift detector; see the test below)
    extra = [f"policy.backend={backend}"] + ([f"policy.safety_space={margin}"] if margin is not None else []) \
        if policy == "orca" else []
    cfg = make_env_config([f"policy={policy}", f"dtype={dtype}", "eval.bootstrap=10", f"env.orca.backend={backend}",
                           *extra])
    robot = make_policy(cfg.policy, to_env_config(cfg.env))
    out = {}
    for humans in (5, 10):
        summary, _, _ = evaluate_setting(robot, cfg, humans, 100)
        out[humans] = tuple(int(round(100 * summary[f"{k}_rate"])) for k in ("success", "collision", "timeout"))
    return out


@pytest.mark.parametrize("dtype, policy", sorted(RECORDED))
def test_recorded_outcomes_of_the_non_learned_robots(dtype, policy):
    assert _outcomes(policy, dtype) == RECORDED[(dtype, policy)]


@pytest.mark.parametrize("policy", ["orca", "social_force"])
def test_float64_outcomes_do_not_depend_on_the_orca_backend(policy):
    assert _outcomes(policy, "float64", backend="torch") == RECORDED[("float64", policy)]


def test_orca_robot_with_navistars_margin_by_default():
    """policy=orca at env=navistar takes the humans' ORCA margin (0.25 m), as NaviSTAR's code runs its ORCA
    robot (99.5 % there over 200 episodes at 10 humans): recorded 2026-12-20."""
    assert _outcomes("orca", "float64", margin=None) == {5: (99, 1, 0), 10: (100, 0, 0)}
