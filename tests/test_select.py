"""`select` (navidiff.deploy.select): the deployed command chosen by the preference among the actor's proposals."""
from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

from navidiff import keys
from navidiff.deploy.export import PolicyCore
from navidiff.deploy.policy import deploy_policy_of, rebuild
from navidiff.deploy.select import PreferenceSelect, SelectSettings, check_select
from navidiff.eval.compliance import step_passes
from navidiff.eval.config_check import check_eval_config
from navidiff.eval.evaluate import recap
from navidiff.envs.transforms import hist_key
from test_navidiff_actor import _setup

pytestmark = pytest.mark.usefixtures("one_thread")

BOX = (-torch.ones(2, dtype=torch.float64), torch.ones(2, dtype=torch.float64))


def _select(mixture: bool = False, **kw) -> PreferenceSelect:
    return PreferenceSelect(check_select({"mode": "preference", **kw}), *BOX, mixture=mixture)


def _scene(human_xy, human_v=(0.0, 0.0), d_star=0.25, side=1.0):
    """One robot (v_pref 1, radius 0.3) and one human (radius 0.3) in the robot-centric frame."""
    agents = torch.zeros(1, 1, 7, dtype=torch.float64)
    agents[0, 0, 0:2] = torch.tensor(human_xy, dtype=torch.float64)
    agents[0, 0, 2:4] = torch.tensor(human_v, dtype=torch.float64)
    agents[0, 0, 4], agents[0, 0, 6] = 0.3, 0.6
    agents[0, 0, 5] = agents[0, 0, 0:2].norm()
    robot = torch.zeros(1, 9, dtype=torch.float64)
    robot[0, 1] = 1.0  # v_pref
    mask, static = torch.ones(1, 1, dtype=torch.bool), torch.zeros(1, 1, dtype=torch.bool)
    pref = torch.tensor([[d_star, side, 1.0]], dtype=torch.float64)
    return agents, mask, static, robot, pref


def _turn(a: float) -> torch.Tensor:
    return torch.tensor([[math.cos(a), math.sin(a)]], dtype=torch.float64)


def test_side_and_gap_choices_by_hand() -> None:
    """A human at rest 2 m ahead, 0.1 m to the right; the actor says (1, 0); rotations +-0.3, +-0.6 rad.

    Side +1 (keep the human on the left): straight on passes it at lateral h x d = -0.1 (right: wrong side, and
    contact); turned -0.3 the lateral is 0.955 * -0.1 + 0.296 * 2 = +0.50 (left, but within r + r_h = 0.6:
    contact); -0.6: +1.05, gap 0.45 >= d* 0.25: no cost but the deviation -> chosen. +0.3 / +0.6 pass on the right.
    Side -1: straight on is the right side but in contact; +0.3 leaves lateral -0.69, gap 0.09, 0.16 m short of d*
    (cost 0.33); +0.6: lateral -1.21, no shortfall -> chosen. Side 0: the contact alone -> +-0.6 tie on cost and
    deviation; the first of the list (-0.6) wins.
    """
    sel = _select(rotations=[-0.6, -0.3, 0.3, 0.6])
    action = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    for side, turn in ((1.0, -0.6), (-1.0, 0.6), (0.0, -0.6)):
        agents, mask, static, robot, pref = _scene((2.0, -0.1), side=side)
        got = sel(action, agents, mask, static, robot, pref)
        torch.testing.assert_close(got, _turn(turn), rtol=0, atol=1e-12)
        costs = sel.costs(sel.proposals(action, None), agents, mask, pref)
        assert costs["side"][0].tolist() == ([1.0, 0.0, 0.0, 1.0, 1.0] if side == 1 else
                                             [0.0, 1.0, 1.0, 0.0, 0.0] if side == -1 else [0.0] * 5)
    agents, mask, static, robot, pref = _scene((2.0, -0.1), side=-1.0)
    gap = sel.costs(sel.proposals(action, None), agents, mask, pref)["gap"][0]
    lateral = math.cos(0.3) * -0.1 - math.sin(0.3) * 2.0  # the +0.3 proposal (index 3)
    assert gap[3].item() == pytest.approx(0.25 - (abs(lateral) - 0.6), abs=1e-9)


def test_nothing_to_honour_keeps_the_action_exactly() -> None:
    """No side asked and the human far off the path, or the human a static obstacle: the actor's action, bit for bit."""
    sel = _select()
    action = torch.tensor([[0.7, 0.2]], dtype=torch.float64)
    agents, mask, static, robot, pref = _scene((2.0, 2.5), side=0.0)
    assert torch.equal(sel(action, agents, mask, static, robot, pref), action)
    agents, mask, _, robot, pref = _scene((1.0, 0.0), side=1.0)  # in the way, but a static obstacle
    assert torch.equal(sel(action, agents, mask, torch.ones_like(mask), robot, pref), action)


def test_candidates_are_proposals() -> None:
    """A diffusion actor's candidate that honours the side is taken over the medoid (the candidates squashed into the
    box as the mixture squashes them)."""
    sel = _select(mixture=True, rotations=[])
    agents, mask, static, robot, pref = _scene((2.0, -0.1), side=1.0)
    medoid = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    good = _turn(-0.6) * 0.9
    cand = torch.atanh(torch.cat([medoid * 0.999, good], dim=0)).unsqueeze(0)  # (1, 2, 2) pre-tanh
    got = sel(medoid, cand, agents, mask, static, robot, pref)
    torch.testing.assert_close(got, good, rtol=0, atol=1e-9)


def test_predicted_passes_are_the_metrics_passes() -> None:
    """On random scenes, the wrong-side passes `PreferenceSelect` predicts for each proposal equal those the
    side_compliance metric (`step_passes`) counts on the constant-velocity motion sampled at 5 ms."""
    gen = torch.Generator().manual_seed(3)
    b, n, horizon, dt = 64, 6, 3.0, 0.005
    sel = _select(horizon=horizon)
    agents = torch.zeros(b, n, 7, dtype=torch.float64)
    agents[..., 0:2] = torch.rand(b, n, 2, generator=gen, dtype=torch.float64) * torch.tensor([8.0, 6.0]) - \
        torch.tensor([1.0, 3.0])
    agents[..., 2:4] = torch.randn(b, n, 2, generator=gen, dtype=torch.float64) * 0.7
    agents[..., 4], agents[..., 6] = 0.3, 0.6
    mask = torch.rand(b, n, generator=gen) < 0.8
    side = torch.randint(0, 2, (b,), generator=gen).to(torch.float64) * 2 - 1
    pref = torch.stack([torch.full((b,), 0.25, dtype=torch.float64), side, torch.ones(b, dtype=torch.float64)], -1)
    action = torch.randn(b, 2, generator=gen, dtype=torch.float64)
    action = action / action.norm(dim=-1, keepdim=True) * (0.4 + 0.6 * torch.rand(b, 1, generator=gen, dtype=torch.float64))
    u = sel.proposals(action, None)  # (B, P, 2)
    got = sel.costs(u, agents, mask, pref)["side"]
    steps = int(round(horizon / dt))
    t = torch.arange(steps + 1, dtype=torch.float64) * dt
    rel = agents[:, None, None, :, 0:2] + (agents[:, None, None, :, 2:4] - u[:, :, None, None, :]) * t[None, None, :, None, None]
    vel = u[:, :, None, :].expand(-1, -1, steps, -1)
    present = mask[:, None, None, :].expand(-1, u.shape[1], steps, -1)
    passed, sides = step_passes(rel[:, :, :-1], rel[:, :, 1:], vel, torch.ones(()), present, sel.settings.side_radius)
    expected = (passed & (sides != side[:, None, None, None])).sum((-1, -2)).to(torch.float64)
    # (a pass within one 5 ms sampling step of the horizon or exactly at the radius could fall either way; none here)
    assert torch.equal(got, expected) and expected.sum() > 100


def test_bad_settings_name_the_field() -> None:
    for node, text in (({"mode": "best"}, "select.mode='best'"), ({"horizon": 0.0}, "select.horizon=0.0"),
                       ({"w_side": -1.0}, "select.w_side=-1.0"), ({"scales": [1.0, 0.0]}, "select.scales"),
                       ({"rotations": [4.0]}, "select.rotations"), ({"foo": 1}, "select.foo: unknown field")):
        with pytest.raises(ValueError, match=text.replace("[", r"\[").replace(".", r"\.")):
            check_select(node)
    cfg, *_ = _setup("navidiff", "eval.select=best")
    with pytest.raises(ValueError, match=r"eval\.select='best'"):
        check_eval_config(cfg)
    cfg, *_ = _setup("navidiff", "eval.select=preference")  # no checkpoint: nothing to rebuild
    with pytest.raises(ValueError, match=r"eval\.select='preference': rebuilds a saved policy: it needs checkpoint="):
        check_eval_config(cfg)
    cfg, *_ = _setup("navidiff", "eval.select=preference", "checkpoint=some/policy.pt")
    check_eval_config(cfg, settings=False)  # (the tiny env's circle holds fewer than eval.humans' 15)


@pytest.mark.parametrize("experiment", ["navidiff", "navistar"])
def test_deploy_policy_and_export_select_alike(experiment: str) -> None:
    """A DeployPolicy with `select` on (the run config's node) and its exported core give the same commands; where
    the selection changed the actor's command the chosen one has a lower predicted cost; off, the actor's own."""
    cfg, env, actor, _ = _setup(experiment, "algo=ppo", "select.mode=preference")
    with torch.no_grad():
        td = env.rollout(4, actor, break_when_any_done=False)[:, -1]
    td[keys.PREFERENCE][:, 1] = torch.tensor([1.0, -1.0, 0.0, 1.0, -1.0, 1.0])
    deploy = deploy_policy_of(actor, cfg)
    assert deploy.select.on and not rebuild(deploy, select=SelectSettings()).select.on
    inputs = tuple(td[hist_key(k)] for k in (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC))
    inputs = (*inputs, td[keys.PREFERENCE])
    select = next(m.module for m in deploy.module[2:] if isinstance(m.module, PreferenceSelect))
    plain, chosen = PolicyCore(actor, inputs[0].shape[1]), PolicyCore(actor, inputs[0].shape[1], select)
    with torch.no_grad():
        a, c = plain(*inputs), chosen(*inputs)
        torch.testing.assert_close(torch.export.export(chosen, inputs).module()(*inputs), c, atol=1e-5, rtol=0)
    last = tuple(x[:, -1] for x in inputs[1:4])
    humans = last[1] & ~last[2]
    st = select.settings

    def total(u: torch.Tensor) -> torch.Tensor:  # the cost of a command as the selection scores it (at most v_pref)
        v_pref = td[keys.ROBOT_RC][:, 1:2]
        u = u * torch.clamp(v_pref / u.norm(dim=-1, keepdim=True).clamp_min(1e-12), max=1.0)
        k = select.costs(u.unsqueeze(1), last[0], humans, td[keys.PREFERENCE])
        return (st.w_side * k["side"] + st.w_gap * k["gap"] + st.w_collision * k["collision"]).squeeze(1)

    moved = (a - c).abs().amax(-1) > 0
    assert bool(moved.any()), "no frame of the tiny rollout had anything to select for"
    assert bool((total(c)[moved] < total(a)[moved]).all())
    assert torch.equal(a[~moved], c[~moved])


def test_recap_names_the_rebuilt_policy() -> None:
    cfg, env, actor, _ = _setup("navidiff", "algo=ppo", "select.mode=none")
    deploy = deploy_policy_of(actor, cfg)
    node = OmegaConf.to_container(cfg.select)
    on, name = recap(deploy, None, "run", "p.pt", "preference", node)
    assert on.select.on and name == "run_select" and on.module[1] is deploy.module[1]
    off, back = recap(on, None, "run", "p.pt", "none", node)
    assert not off.select.on and back == "run_noselect"
    assert recap(deploy, None, "run", "p.pt", "none", node) == (deploy, "run")
    with pytest.raises(ValueError, match="select"):
        recap(deploy, None, "run", "p.pt", "ranked", node)
