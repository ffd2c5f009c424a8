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
