"""Reading navidiff's torch files (checkpoints, policies, exported programs) with errors a user can act on."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

__all__ = ["read_file"]


def read_file(path: str | Path, what: str = "checkpoint", loader: Any = None) -> Any:
    """``torch.load`` (or ``loader(path)``) of a navidiff file, with errors that name it and say what to do.

    A missing path raises FileNotFoundError; a truncated or corrupt file (a torn copy, a partial
    download, another format) raises ValueError naming the path and the reader's own error, instead
    of a bare ``UnpicklingError`` or zip error. navidiff writes its files atomically
    (`atomic_save`), so a torn file never comes from a killed run.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {str(path)!r}: no such file")
    try:
        return loader(path) if loader is not None else torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - every reader failure means the same to the user
        raise ValueError(
            f"{what} {str(path)!r} ({path.stat().st_size} bytes) cannot be read: {type(err).__name__}: "
            f"{str(err).splitlines()[0][:200] if str(err) else ''} -- the file is truncated, corrupt or not "
            "a torch file; copy it again from where it was written (navidiff writes it atomically), or, for a "
            "run folder's checkpoint.pt, delete it to start that run afresh"
        ) from err
