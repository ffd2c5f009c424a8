"""Counter-based random numbers: every draw of an episode is a pure function of (seed, slot, episode index).

An env holds no generator state but one int64 key per env, the key of the episode it runs
(`episode_keys`): ``key = fold(seed, slot, episode)``, where the *slot* is the env's stream (training env
``b`` is slot ``b``; evaluation episode ``i`` is slot ``i``, episode 0) and *episode* counts the episodes
that slot has run. A draw (`uniform`) hashes the episode key with the draw's counters (what it is for,
the agent, the rejection round, the step ...) and the element index. So a scene, its preference draw
and every goal change of its humans depend on the episode alone: not on how many envs run beside it,
on which batch row it lands, or on the order in which other episodes reset.

The hash is a 32-bit integer finaliser (xor-shift-multiply, multipliers below 2^31 so that every
product stays inside int64) on int64 tensors (one fused Numba pass on CPU, torch ops elsewhere): the
same integers on every device, so CPU and CUDA envs give the same scenes. float32 uniforms take 24
hashed bits, float64 ones 53 bits from two hashes, both in [0, 1). Quality is checked in tests/test_rng.py (moments, bins, no correlation between streams).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import torch
from torch import Tensor

try:  # numba is a dependency (the fused ORCA); without it the same integers come from torch ops
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None

__all__ = ["MASK32", "TAG", "episode_keys", "fold", "mix32", "njit", "seed_key", "uniform"]


def njit(fn=None, **options):
    """``numba.njit`` with the options every kernel of `navidiff.sim` uses: compiled on first use and cached
    beside its file (``cache=True``), the GIL released, and NumPy's error model: a float division by zero
    gives inf / nan, as torch does, instead of raising, so the compiled loops carry no zero-test branch
    (the ORCA kernel ~10 % faster, interleaved timing, with the same bits). ``@njit`` or ``@njit(inline="always")``."""
    jit = numba.njit(cache=True, nogil=True, error_model="numpy", **options)
    return jit if fn is None else jit(fn)

MASK32 = 0xFFFFFFFF
_M1, _M2 = 0x7FEB352D, 0x68E31DA5  # odd multipliers < 2^31: x * m < 2^63 for x < 2^32
_SALT = 0x632BE5AB  # added to a counter before it is hashed, so that counter 0 does not hash to 0

# What a draw is for (the first counter of every `uniform` call); new tags get new numbers.
TAG = {
    "attributes": 1,  # per-agent radius and v_pref (randomize_attributes)
    "robot": 2,  # the robot's start angle
    "side": 3,  # square crossing: the side of human i
    "place": 4,  # rejection candidates of agent i, phase (start / goal), round r
    "preference": 5,  # the episode's [social distance, side, speed fraction]
    "goal_coin": 6,  # at step t: does a human that may change its goal change it
    "goal": 7,  # at step t: candidates of human h's new goal, round r
    "replay": 8,  # replay scenes: start index, swap and jitter candidates, round r
}


def _mix(x):
    """The finaliser's arithmetic, written once for Python ints, int64 tensors and (compiled below) Numba."""
    x = x ^ (x >> 16)
    x = (x * _M1) & MASK32
    x = x ^ (x >> 15)
    x = (x * _M2) & MASK32
    return x ^ (x >> 16)


if numba is not None:
    _mix_nb = njit(_mix, inline="always")

    @njit
    def _mix_array(x: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
        out = np.empty_like(x)
        flat, res = x.ravel(), out.ravel()
        for i in range(flat.shape[0]):
            res[i] = _mix_nb(flat[i])
        return out

    @njit(inline="always")
    def _u_nb(k, e, wide):  # pragma: no cover - compiled
        """Element e of the draw with folded key k: float64 value on the float32 (24-bit) or float64 grid."""
        if wide:
            hi = _mix_nb(k ^ _mix_nb(2 * e + _SALT)) >> 5
            lo = _mix_nb(k ^ _mix_nb(2 * e + 1 + _SALT)) >> 6
            return (hi * 67108864 + lo) * (1.0 / 9007199254740992.0)
        return (_mix_nb(k ^ _mix_nb(e + _SALT)) >> 8) * (1.0 / 16777216.0)

    @njit(inline="always")
    def _fold_nb(key, counters):  # pragma: no cover - compiled
        """`fold` of one key with a 1-D array of counters."""
        h = 0
        for j in range(counters.shape[0]):
            h = _mix_nb(h ^ _mix_nb((counters[j] + _SALT) & MASK32))
        return _mix_nb(key ^ h)

    @njit
    def _fold_rows(key: np.ndarray, ctr: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
        """`fold` row by row: key (P,), counters (P, m) -> (P,)."""
        out = np.empty_like(key)
        for p in range(key.shape[0]):
            out[p] = _fold_nb(key[p], ctr[p])
        return out

    @njit
    def _uniform_nb(key: np.ndarray, ctr: np.ndarray, n: int, wide: bool) -> np.ndarray:  # pragma: no cover
        """`uniform` in one pass: key (P,), counters (P, m) -> (P, n) float64 values (float32 grid if not wide)."""
        out = np.empty((key.shape[0], n), dtype=np.float64)
        for p in range(key.shape[0]):
            k = _fold_nb(key[p], ctr[p])
            for e in range(n):
                out[p, e] = _u_nb(k, e, wide)
        return out


def mix32(x: int | Tensor) -> int | Tensor:
    """The 32-bit finaliser on values in [0, 2^32) (a Python int or an int64 tensor): a bijection of
    [0, 2^32) with good avalanche. Large CPU tensors take one fused Numba pass (when numba is installed),
    everything else the same arithmetic directly: the same integers."""
    if isinstance(x, Tensor) and numba is not None and x.device.type == "cpu" and x.numel() >= 64:
        return torch.from_numpy(_mix_array(x.contiguous().numpy()))
    return _mix(x)


def _combine(counters: tuple[int | Tensor, ...], device: torch.device) -> int | Tensor:
    """The counters hashed into one value: ``h <- mix32(h ^ mix32((c + salt) mod 2^32))`` from h = 0; a
    Python int while every counter is one, an int64 tensor (broadcast) once one is a tensor."""
    h: int | Tensor = 0
    for c in counters:
        c = c.to(device=device, dtype=torch.int64) if isinstance(c, Tensor) else int(c)
        h = mix32(h ^ mix32((c + _SALT) & MASK32))
    return h


def fold(key: Tensor, *counters: int | Tensor) -> Tensor:
    """``key`` (int64, any shape) combined with the counters (ints or int64 tensors broadcasting with
    ``key``): ``mix32(key ^ combine(counters))``, `_combine` hashing the counters in order. On CPU with numba
    one compiled pass (`_fold_nb` row by row), elsewhere `_fold_torch`: the same integers."""
    if numba is None or key.device.type != "cpu":
        return _fold_torch(key, *counters)
    shapes = {c.shape for c in counters if isinstance(c, Tensor)} - {key.shape}
    shape = torch.broadcast_shapes(key.shape, *shapes) if shapes else key.shape
    ctr = torch.stack([torch.as_tensor(c, dtype=torch.int64).expand(shape).reshape(-1) for c in counters], -1) \
        if counters else torch.zeros(math.prod(shape), 0, dtype=torch.int64)
    out = _fold_rows(key.expand(shape).reshape(-1).contiguous().numpy(), ctr.contiguous().numpy())
    return torch.from_numpy(out).reshape(shape)


def _fold_torch(key: Tensor, *counters: int | Tensor) -> Tensor:
    """`fold` by torch ops (any device)."""
    h = _combine(counters, key.device)
    return mix32(key ^ h)


@functools.lru_cache(maxsize=64)
def _element_hash(n: int, device: str, parity: int) -> Tensor:
    """``mix32(k * idx + parity + salt)`` over the element indices idx < n (k = 1 for float32 draws, 2 with
    the float64 parities), cached: the per-element part of every draw of n values."""
    idx = torch.arange(n, dtype=torch.int64, device=device)
    step = 1 if parity < 0 else 2
    return mix32(step * idx + max(parity, 0) + _SALT)


def seed_key(seed: int, device: torch.device | str = "cpu") -> Tensor:
    """The 0-d int64 key of an integer seed (any non-negative int below 2^63)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ValueError(f"seed={seed!r}: must be an integer in [0, 2^63)")
    base = torch.tensor(0, dtype=torch.int64, device=device)
    return fold(base, seed & MASK32, seed >> 32)


def episode_keys(seed: int | Tensor, slot: Tensor, episode: Tensor) -> Tensor:
    """(P,) keys of the episodes ``episode`` (P,) of the slots ``slot`` (P,) under ``seed`` (an int or
    its `seed_key`)."""
    base = seed_key(seed, slot.device) if isinstance(seed, int) else seed.to(slot.device)
    return fold(base.expand(slot.shape), slot, episode)


def uniform(key: Tensor, shape: tuple[int, ...], dtype: torch.dtype, *counters: int | Tensor) -> Tensor:
    """U[0, 1) of shape ``(P, *shape)``: row p from ``key[p]`` (P,) and the ``counters`` (ints or (P,) tensors,
    the first one a `TAG`), element e from its index; on ``key``'s device.

    The value at (p, e) depends on (key[p], counters, e) only, never on P or on the other rows.
    """
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"uniform: dtype={dtype}; expected torch.float32 or torch.float64")
    n = math.prod(shape)
    if numba is not None and key.device.type == "cpu" and key.numel() * n >= 64:
        ctr = torch.stack([torch.as_tensor(c, dtype=torch.int64).expand(key.shape) for c in counters], dim=-1) \
            if counters else torch.zeros(key.shape[0], 0, dtype=torch.int64)
        out = torch.from_numpy(_uniform_nb(key.contiguous().numpy(), ctr.contiguous().numpy(), n,
                                           dtype == torch.float64)).to(dtype)
        return out.reshape(key.shape[0], *shape)
    return _uniform_torch(key, n, dtype, counters).reshape(key.shape[0], *shape)


def _uniform_torch(key: Tensor, n: int, dtype: torch.dtype, counters: tuple[int | Tensor, ...]) -> Tensor:
    """`uniform` by torch ops (any device): (P, n)."""
    k = _fold_torch(key, *counters).unsqueeze(-1)  # (P, 1)
    dev = str(key.device)
    if dtype == torch.float32:
        h = mix32(k ^ _element_hash(n, dev, -1))
        return (h >> 8).to(torch.float32) * (1.0 / 16777216.0)
    hi = mix32(k ^ _element_hash(n, dev, 0)) >> 5  # 27 bits
    lo = mix32(k ^ _element_hash(n, dev, 1)) >> 6  # 26 bits
    return (hi * 67108864 + lo).to(torch.float64) * (1.0 / 9007199254740992.0)
