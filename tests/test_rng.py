"""Counter-based episode randomness (navidiff.sim.rng): exact integers, uniform values, independent streams."""
from __future__ import annotations

import pytest
import torch

from navidiff.sim.rng import MASK32, TAG, _fold_torch, episode_keys, fold, mix32, seed_key, uniform

N = 200_000


def _mix_python(x: int) -> int:
    """The finaliser in plain Python integers (an independent reference of the torch version)."""
    x ^= x >> 16
    x = (x * 0x7FEB352D) & MASK32
    x ^= x >> 15
    x = (x * 0x68E31DA5) & MASK32
    return x ^ (x >> 16)


def test_mix32_matches_plain_integer_arithmetic_and_is_injective() -> None:
    x = torch.randint(0, 2**32, (5000,), generator=torch.Generator().manual_seed(0), dtype=torch.int64)
    x = torch.cat([x, torch.tensor([0, 1, MASK32, 2**31, 2**31 - 1])])
    assert mix32(x).tolist() == [_mix_python(v) for v in x.tolist()]
    assert mix32(x[:50]).tolist() == [_mix_python(v) for v in x[:50].tolist()]  # the torch-ops path (< 64)
    y = mix32(torch.arange(N, dtype=torch.int64))
    assert y.unique().numel() == N and int(y.max()) <= MASK32 and int(y.min()) >= 0  # a bijection of [0, 2^32)


def test_fold_and_keys_match_plain_integer_arithmetic() -> None:
    def fold_py(k: int, *cs: int) -> int:
        h = 0
        for c in cs:
            h = _mix_python(h ^ _mix_python((c + 0x632BE5AB) & MASK32))
        return _mix_python(k ^ h)

    seed = 2**40 + 12345
    assert int(seed_key(seed)) == fold_py(0, seed & MASK32, seed >> 32)
    keys = episode_keys(seed, torch.tensor([0, 7, 7]), torch.tensor([0, 0, 3]))
    assert keys.tolist() == [fold_py(int(seed_key(seed)), s, e) for s, e in ((0, 0), (7, 0), (7, 3))]
    assert fold(torch.tensor(5), 1, 2).item() == fold_py(5, 1, 2)
    many = torch.arange(300, dtype=torch.int64)
    assert fold(many, 9, many).tolist() == [fold_py(k, 9, k) for k in range(300)]  # the fused (Numba) path
    assert _fold_torch(many, 9, many).tolist() == [fold_py(k, 9, k) for k in range(300)]  # torch ops (CUDA)
    grid = fold(torch.tensor([[3], [4]]), torch.tensor([1, 2, 5]), 7)  # broadcast counters: (2, 1) x (3,)
    assert grid.tolist() == [[fold_py(k, c, 7) for c in (1, 2, 5)] for k in (3, 4)]
    assert fold(torch.tensor([11]), ).tolist() == [fold_py(11)] == _fold_torch(torch.tensor([11])).tolist()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_uniforms_are_uniform_and_row_local(dtype: torch.dtype) -> None:
    key = episode_keys(3, torch.arange(N // 50), torch.zeros(N // 50, dtype=torch.int64))
    u = uniform(key, (50,), dtype, TAG["place"], 2, 0, 5)
    assert u.shape == (N // 50, 50) and u.dtype == dtype
    assert float(u.min()) >= 0.0 and float(u.max()) < 1.0
    flat = u.double().flatten()
    sd = (1 / 12 / N) ** 0.5
    assert abs(float(flat.mean()) - 0.5) < 4 * sd
    assert abs(float(flat.var()) - 1 / 12) < 0.002
    counts = torch.bincount((flat * 64).long(), minlength=64).double()
    chi2 = float(((counts - N / 64) ** 2 / (N / 64)).sum())
    assert chi2 < 103.4  # 63 degrees of freedom, p = 0.001
    # a row depends on its key alone: any subset or order of rows gives the same values
    idx = torch.tensor([5, 0, 3999])
    assert torch.equal(uniform(key[idx], (50,), dtype, TAG["place"], 2, 0, 5), u[idx])
    if dtype == torch.float64:  # 53 bits, not a float32 widened
        assert (flat * 2**24 != torch.floor(flat * 2**24)).float().mean() > 0.99


def test_neighbouring_slots_episodes_and_counters_are_uncorrelated() -> None:
    n = N // 4
    slot = torch.arange(n)
    zero = torch.zeros(n, dtype=torch.int64)
    base = uniform(episode_keys(1, slot, zero), (1,), torch.float64, TAG["robot"])[:, 0]
    others = {
        "next slot": uniform(episode_keys(1, slot + 1, zero), (1,), torch.float64, TAG["robot"])[:, 0],
        "next episode": uniform(episode_keys(1, slot, zero + 1), (1,), torch.float64, TAG["robot"])[:, 0],
        "next seed": uniform(episode_keys(2, slot, zero), (1,), torch.float64, TAG["robot"])[:, 0],
        "other tag": uniform(episode_keys(1, slot, zero), (1,), torch.float64, TAG["side"])[:, 0],
        "next element": uniform(episode_keys(1, slot, zero), (2,), torch.float64, TAG["robot"])[:, 1],
    }
    for name, other in others.items():
        r = float(torch.corrcoef(torch.stack([base, other]))[0, 1])
        assert abs(r) < 4 / n**0.5, name


def test_seed_and_dtype_are_checked() -> None:
    with pytest.raises(ValueError, match=r"seed=-1: must be an integer in \[0, 2\^63\)"):
        seed_key(-1)
    with pytest.raises(ValueError, match=r"dtype=torch.float16"):
        uniform(torch.zeros(2, dtype=torch.int64), (1,), torch.float16, TAG["robot"])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_cpu_draws_equal_the_torch_ops(dtype: torch.dtype) -> None:
    """The one-pass Numba `uniform` (CPU) and the torch-ops path (any device) give the same values."""
    from navidiff.sim.rng import _uniform_torch

    key = episode_keys(9, torch.arange(500), torch.full((500,), 4))
    step = torch.arange(500) * 3
    fused = uniform(key, (8, 3), dtype, TAG["goal"], step, 5, 2)
    plain = _uniform_torch(key, 24, dtype, (TAG["goal"], step, 5, 2)).reshape(500, 8, 3)
    assert torch.equal(fused, plain)
