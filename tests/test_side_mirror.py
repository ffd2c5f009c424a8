"""`model.actor.side_mirror`: a side -1 request is the mirror image of a side +1 request, exactly."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navidiff import keys
from navidiff.deploy.export import PolicyCore
from navidiff.envs.transforms import hist_key
from navidiff.models.factory import make_eps_aux_loss
from navidiff.models.mirror import MIRRORED_INPUTS, mirror_sign, reflect, reflect_action, reflect_inputs
from test_navidiff_actor import _setup
from test_preference_inputs import _deterministic as _act

pytestmark = pytest.mark.usefixtures("one_thread")


def test_reflect_by_hand() -> None:
    pref = torch.tensor([[0.3, -1.0, 1.0], [0.3, 0.0, 1.0], [0.3, 1.0, 0.6]])
    sign = mirror_sign(pref)
    assert sign.tolist() == [-1.0, 1.0, 1.0]
    x = torch.arange(12.0).view(3, 2, 2)  # (B, K, 2)
    got = reflect(x, sign, (1,))
    assert got.tolist() == [[[0, -1], [2, -3]], [[4, 5], [6, 7]], [[8, 9], [10, 11]]]
    robot = torch.arange(9.0).expand(3, 9)
    assert reflect(robot, sign, MIRRORED_INPUTS[keys.ROBOT_RC])[0].tolist() == [0, 1, -2, 3, 4, -5, 6, -7, 8]


def _mirror_world(td, side: float):
    """The same observation reflected about the goal axis, its request set to ``side``."""
    out = td.clone()
    present = {k: out.get(k) for k in MIRRORED_INPUTS if k in out.keys(include_nested=True)}
    out.update(reflect_inputs(present, -torch.ones(td.batch_size)))
    out[keys.PREFERENCE][:, 1] = side  # the request as asked, not its reflection
    return out


def _frame(env, actor):
    with torch.no_grad():
        return env.rollout(4, actor, break_when_any_done=False)[:, -1]  # a frame with motion and a full history


@pytest.mark.parametrize("experiment", ["navidiff", "navistar"])
def test_side_minus_one_is_the_mirror_image_of_side_plus_one(experiment: str) -> None:
    flip = -torch.ones(6)
    for mirror in (True, False):
        _, env, actor, _ = _setup(experiment, "algo=ppo", f"model.actor.side_mirror={str(mirror).lower()}")
        with torch.no_grad():  # perturbed weights: the networks' outputs depend on y
            for p in actor.parameters():
                p.add_(0.3 * torch.randn_like(p))
        td = _frame(env, actor)
        left = td.clone()
        left[keys.PREFERENCE][:, 1] = -1.0
        right = _mirror_world(td, 1.0)
        a, b = _act(actor, left)[keys.ACTION], _act(actor, right)[keys.ACTION]
        assert (a - b).abs().max() > 1e-3  # the two worlds differ
        assert torch.allclose(a, reflect_action(b, flip), atol=1e-5) is mirror, (experiment, mirror)
        if not mirror:
            continue
        # the distribution too: log-prob of an action = log-prob of its reflection in the mirror world
        action = torch.rand(6, 2) * 2 - 1
        with torch.no_grad():
            lp_left = actor.get_dist(left.clone()).log_prob(action)
            lp_right = actor.get_dist(right.clone()).log_prob(reflect_action(action, flip))
        torch.testing.assert_close(lp_left, lp_right, atol=1e-4, rtol=1e-5)
        assert keys.PREFERENCE in actor.in_keys
        # side +1 (and 0) rows pass through unreflected: the wrapper's output is its stages' own
        plus = td.clone()
        plus[keys.PREFERENCE][:, 1] = 1.0
        inner = actor.module[0].module
        loc = keys.CAND_ACTIONS if experiment == "navidiff" else keys.LOC
        with torch.no_grad():
            torch.testing.assert_close(actor.module[0](plus.clone())[loc], inner(plus.clone())[loc])


def test_aux_loss_works_in_the_canonical_frame() -> None:
    """The denoiser's epsilon loss of a side -1 step = that of its mirror-world side +1 step (reflected action)."""
    _, env, actor, _ = _setup("navidiff", "algo=ppo", "model.actor.side_mirror=true")
    with torch.no_grad():  # a denoiser whose prediction depends on its input
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    td = _frame(env, actor)
    td[keys.PREFERENCE][:, 1] = -1.0
    mirrored = _mirror_world(td, 1.0)
    mirrored[keys.ACTION] = reflect_action(td[keys.ACTION], -torch.ones(6))
    aux = make_eps_aux_loss(actor)
    losses = []
    for batch in (td, mirrored, td.clone().set(keys.ACTION, mirrored[keys.ACTION])):
        torch.manual_seed(3)
        losses.append(aux(batch))
    torch.testing.assert_close(losses[0], losses[1])
    assert (losses[0] - losses[2]).abs() > 1e-4  # the stored action matters: it is reflected, not ignored


def test_collected_log_prob_is_what_the_ppo_loss_recomputes() -> None:
    """Random-mode collection through the wrapper: the stored ``action_log_prob`` of every step (side -1 rows
    reflected, the others not) is the recomputed ``get_dist(td).log_prob(action)`` the PPO ratio divides by."""
    _, env, actor, _ = _setup("navidiff", "algo=ppo", "model.actor.side_mirror=true",
                              "env.preference.sides=[-1,0,1]")
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(5, actor, break_when_any_done=False)
    assert (td[keys.PREFERENCE][..., 1] < 0).any() and (td[keys.PREFERENCE][..., 1] >= 0).any()
    with torch.no_grad():
        again = actor.get_dist(td.clone()).log_prob(td[keys.ACTION])
    torch.testing.assert_close(again, td[keys.ACTION_LOG_PROB], atol=1e-4, rtol=1e-5)


def test_bad_value() -> None:
    with pytest.raises(ValueError, match="actor.side_mirror='yes': must be true or false"):
        _setup("navistar", "model.actor.side_mirror=yes")
    assert hist_key(keys.ROBOT_RC) in MIRRORED_INPUTS


@pytest.mark.parametrize("experiment", ["navidiff", "navistar"])
def test_export_core_and_its_program_give_the_mirrored_actors_actions(experiment: str) -> None:
    """PolicyCore of a mirrored actor (side -1, 0 and +1 rows in one batch) = the eager deterministic action;
    torch.export of it too; and without the reflection (a plain core on the same stages) side -1 rows differ."""
    _, env, actor, _ = _setup(experiment, "algo=ppo", "model.actor.side_mirror=true")
    with torch.no_grad():
        for p in actor.parameters():
            # at 0.3, saturated candidates tie for the medoid and eager and core break the tie apart
            p.add_(0.1 * torch.randn_like(p))
    td = _frame(env, actor)
    td[keys.PREFERENCE][:, 1] = torch.tensor([-1.0, 0.0, 1.0, -1.0, 1.0, -1.0])
    eager = _act(actor, td.clone())[keys.ACTION]
    inputs = tuple(td[hist_key(k)] for k in (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC))
    inputs = (*inputs, td[keys.PREFERENCE])
    core = PolicyCore(actor, inputs[0].shape[1])
    with torch.no_grad():
        torch.testing.assert_close(core(*inputs), eager, atol=1e-5, rtol=0)
        program = torch.export.export(core, inputs)
        torch.testing.assert_close(program.module()(*inputs), eager, atol=1e-5, rtol=0)
        core.mirror = False  # the stages alone read side -1 as asked: other actions on those rows
        plain = core(*inputs)
    left = td[keys.PREFERENCE][:, 1] < 0
    assert (plain[left] - eager[left]).abs().max() > 1e-3
    torch.testing.assert_close(plain[~left], eager[~left], atol=1e-5, rtol=0)


@pytest.mark.parametrize("experiment", ["navidiff", "navistar"])
def test_canonical_side_minus_one_serves_each_request_as_the_other(experiment: str) -> None:
    """``canonical_side`` -1 (navidiff.train.habit swaps to it): the same weights act on a side +1 request as the
    default mirror on side -1, and the other way round; side 0 is unchanged; action and log-prob alike. The
    exported core and the shared-encoder critic follow it."""
    from navidiff.models.factory import make_critic

    _, env, actor, _ = _setup(experiment, "algo=ppo", "model.actor.side_mirror=true")
    _, _, swapped, _ = _setup(experiment, "algo=ppo", "model.actor.side_mirror=true", "model.actor.canonical_side=-1")
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.1 * torch.randn_like(p))
    swapped.load_state_dict(actor.state_dict())  # the option adds no weights
    td = _frame(env, actor)
    td[keys.PREFERENCE][:, 1] = torch.tensor([-1.0, 0.0, 1.0, -1.0, 1.0, -1.0])
    other = td.clone()
    other[keys.PREFERENCE][:, 1] = -td[keys.PREFERENCE][:, 1]
    a, b = _act(actor, other.clone())[keys.ACTION], _act(swapped, td.clone())[keys.ACTION]
    torch.testing.assert_close(b, a, atol=1e-6, rtol=0)
    same = _act(actor, td.clone())[keys.ACTION]
    sided = td[keys.PREFERENCE][:, 1] != 0
    assert (same[sided] - b[sided]).abs().max() > 1e-3  # the swap changes the sided rows ...
    torch.testing.assert_close(same[~sided], b[~sided], atol=1e-6, rtol=0)  # ... and only those
    action = torch.rand(6, 2) * 2 - 1
    with torch.no_grad():
        torch.testing.assert_close(swapped.get_dist(td.clone()).log_prob(action),
                                   actor.get_dist(other.clone()).log_prob(action), atol=1e-5, rtol=1e-5)
    inputs = tuple(td[hist_key(k)] for k in (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC))
    with torch.no_grad():
        core = PolicyCore(swapped, inputs[0].shape[1])(*inputs, td[keys.PREFERENCE])
    torch.testing.assert_close(core, b, atol=1e-5, rtol=0)
    cfg = _setup(experiment, "algo=ppo", "model.actor.side_mirror=true", "model.critic.share_encoder=true")[0]
    critic = make_critic(cfg.model, env, swapped)
    assert critic[0].side() == -1.0
    swapped.module[0].canonical_side = 1.0  # a live swap reaches the critic too
    assert critic[0].side() == 1.0


def test_canonical_side_is_checked() -> None:
    with pytest.raises(ValueError, match=r"actor.canonical_side=2: must be 1 .* or -1"):
        _setup("navistar", "model.actor.side_mirror=true", "model.actor.canonical_side=2")
    with pytest.raises(ValueError, match="actor.canonical_side=-1 needs actor.side_mirror=true"):
        _setup("navistar", "model.actor.side_mirror=false", "model.actor.canonical_side=-1")
    pref = torch.tensor([[0.3, -1.0, 1.0], [0.3, 0.0, 1.0], [0.3, 1.0, 0.6]])
    assert mirror_sign(pref, -1.0).tolist() == [1.0, 1.0, -1.0]
    canon = reflect_inputs({keys.PREFERENCE: pref}, mirror_sign(pref, -1.0), -1.0)[keys.PREFERENCE]
    assert canon[:, 1].tolist() == [1.0, 0.0, 1.0]  # every request read as +1
