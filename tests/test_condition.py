"""The condition I_C: preference passthrough, pooled static-obstacle features, invariances."""
from __future__ import annotations

import pytest
import torch

from navidiff.models.condition import ConditionEncoder


def _inputs(b: int = 5, t: int = 3, n: int = 6, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    pref = torch.rand(b, 3, generator=g, dtype=torch.float64)
    agents = torch.randn(b, t, n, 7, generator=g, dtype=torch.float64)
    mask = torch.ones(b, t, n, dtype=torch.bool)
    mask[:, :, -1] = False  # one padded slot
    static = torch.zeros(b, t, n, dtype=torch.bool)
    static[:, :, 1:3] = True  # two static obstacles
    static[0] = False  # env 0 has none
    return pref, agents, mask, static


def test_condition_layout_and_hand_pooled_values() -> None:
    torch.manual_seed(0)
    enc = ConditionEncoder(7, history=3, width=4).double()
    pref, agents, mask, static = _inputs()
    cond = enc(pref, agents, mask, static)
    assert cond.shape == (5, 3 + 8) and enc.out_dim == 11
    assert torch.equal(cond[:, :3], pref)
    assert torch.equal(cond[0, 3:], torch.zeros(8))  # no static obstacle: both pools are 0
    phi = enc.phi(agents[:, -1, 1:3])  # (B, 2, width): the obstacles of the newest frame
    torch.testing.assert_close(cond[1:, 3:7], phi[1:].mean(1))
    torch.testing.assert_close(cond[1:, 7:], phi[1:].amax(1))


def test_condition_reads_only_the_newest_frame_and_ignores_padding_and_order() -> None:
    torch.manual_seed(0)
    enc = ConditionEncoder(7, history=3, width=4).double()
    pref, agents, mask, static = _inputs()
    ref = enc(pref, agents, mask, static)
    older = agents.clone()
    older[:, :-1] = 1e3
    garbage = agents.clone()
    garbage[:, :, -1] = -7e2  # the padded slot
    perm = torch.tensor([0, 2, 1, 5, 4, 3])
    moved = enc(pref, agents[:, :, perm], mask[:, :, perm], static[:, :, perm])
    for out in (enc(pref, older, mask, static), enc(pref, garbage, mask, static), moved):
        torch.testing.assert_close(out, ref)
    flat = ConditionEncoder(7, history=0, width=4).double()
    flat.load_state_dict(enc.state_dict())
    torch.testing.assert_close(flat(pref, agents[:, -1], mask[:, -1], static[:, -1]), ref)


@pytest.mark.parametrize("field", ["width", "hidden"])
def test_condition_bad_sizes_name_the_field(field: str) -> None:
    with pytest.raises(ValueError, match=f"condition.{field}=0"):
        ConditionEncoder(7, history=0, **{field: 0})


def test_pref_norm_centres_and_scales_only_the_preference_columns() -> None:
    """normalize: cond's first 3 columns = (pref - [0.4, 0, 0.8]) / [0.2, 1, 0.2] (hand values: 0.2 m -> -1,
    0.6 m -> +1, f* 0.6 -> -1, 1.0 -> +1, the side as given), the pooled columns unchanged; the state_dict is the
    plain encoder's, so a checkpoint loads either way; a non-bool is refused naming the field."""
    torch.manual_seed(0)
    plain = ConditionEncoder(7, history=3, width=4).double()
    norm = ConditionEncoder(7, history=3, width=4, normalize=True).double()
    assert set(norm.state_dict()) == set(plain.state_dict())
    norm.load_state_dict(plain.state_dict())
    _, agents, mask, static = _inputs(b=2)
    pref = torch.tensor([[0.2, -1.0, 0.6], [0.6, 1.0, 1.0]], dtype=torch.float64)
    got, ref = norm(pref, agents, mask, static), plain(pref, agents, mask, static)
    torch.testing.assert_close(got[:, :3], torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]], dtype=torch.float64))
    torch.testing.assert_close(got[:, 3:], ref[:, 3:])
    with pytest.raises(ValueError, match="actor.pref_norm=1"):
        ConditionEncoder(7, history=0, normalize=1)


def test_pref_norm_reaches_the_navidiff_actor_from_the_config() -> None:
    from navidiff import keys
    from test_navidiff_actor import _setup

    outs = {}
    for flag in ("false", "true"):
        _, env, actor, _ = _setup("navidiff", f"model.actor.pref_norm={flag}")
        td = env.reset()
        with torch.no_grad():
            actor(td)
        outs[flag] = (td[keys.PREFERENCE], td[keys.COND][:, :3])
    canonical = {}  # experiment=navidiff's side mirror: I_C reads side -1 requests as +1
    for flag, (pref, _) in outs.items():
        canonical[flag] = torch.cat([pref[:, :1], pref[:, 1:2].abs(), pref[:, 2:]], dim=-1)
        assert (pref[:, 1] < 0).any()  # a side -1 row is among the drawn requests
    torch.testing.assert_close(outs["false"][1], canonical["false"])
    torch.testing.assert_close(outs["true"][1], (canonical["true"] - torch.tensor([0.4, 0.0, 0.8])) / torch.tensor([0.2, 1.0, 0.2]))


def test_an_encoder_pickled_before_pref_norm_still_runs_raw() -> None:
    """A policy.pt saved before the option holds a ConditionEncoder without ``normalize`` or its buffers: unpickled
    by today's class it must give the raw preference (it did not: AttributeError in every Table P grid)."""
    import io

    torch.manual_seed(0)
    enc = ConditionEncoder(7, history=3, width=4).double()
    pref, agents, mask, static = _inputs()
    ref = enc(pref, agents, mask, static)
    del enc.__dict__["normalize"]  # the attributes an old pickle lacks
    for name in ("centre", "spread"):
        del enc._buffers[name]
    buf = io.BytesIO()
    torch.save(enc, buf)
    buf.seek(0)
    old = torch.load(buf, weights_only=False)
    torch.testing.assert_close(old(pref, agents, mask, static), ref)
