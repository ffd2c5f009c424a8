"""Shared test helpers: the location of the reference data in ``<repo>/../shared/data``, one-thread fixture."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


def shared_data_path(*parts: str) -> Path:
    """Path of a reference file under ``<repo>/../shared/data``; raises naming the path if missing."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(
            f"reference data not found: {path} (tests expect the shared data folder at "
            f"<repo>/../shared/data = {SHARED_DATA}; see shared/data/README.md)"
        )
    return path


@pytest.fixture
def shared_data() -> Callable[..., Path]:
    """Fixture form of :func:`shared_data_path`, so tests need not import conftest."""
    return shared_data_path


@pytest.fixture
def one_thread() -> Iterator[None]:
    """One intra-op thread for the test (tiny tensors: faster than two threads contending), restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def first_keys(seed: int, b: int, episode: int = 0) -> "torch.Tensor":
    """(b,) episode keys: episode ``episode`` of slots 0 .. b-1 under ``seed`` (navidiff.sim.rng)."""
    import torch

    from navidiff.sim.rng import episode_keys

    slot = torch.arange(b)
    return episode_keys(seed, slot, torch.full_like(slot, episode))


def encoder_inputs(seed: int = 0, history: int = 4, batch: tuple[int, ...] = (3,), n: int = 5,
                   robot_dim: int = 9, agent_dim: int = 7) -> list["torch.Tensor"]:
    """Random encoder inputs: robot (*b, T, 9), agents (*b, T, N, 7), mask, is_static (*b, T, N) (no T if history 0).

    Slot 0 is a real agent everywhere, the last slot is padded in every frame, slot 2 is a static obstacle,
    and (history > 1) one agent (dis)appears inside the window.
    """
    g = torch.Generator().manual_seed(seed)
    t = (history,) if history else ()
    robot = torch.randn(*batch, *t, robot_dim, generator=g)
    agents = torch.randn(*batch, *t, n, agent_dim, generator=g)
    mask = torch.rand(*batch, *t, n, generator=g) > 0.3
    mask[..., 0] = True
    mask[..., -1] = False
    if history > 1:
        mask[0, 1, 1] = ~mask[0, 1, 1]
    static = torch.zeros_like(mask)
    static[..., 2] = True
    return [robot, agents, mask, static]
