"""Run loggers: one CSV row per iteration in the run folder, optionally Weights & Biases.

The CSV writer is navidiff's own (torchrl's ``CSVLogger`` appends to an existing file when a run
is repeated under the same name). It is resume-aware: :meth:`CSVWriter.truncate` drops every row
after the checkpoint's iteration (rows of a killed run's lost iterations, a half-written last
line), so a resumed run continues the file without duplicates. A column first seen after row 1
(validation metrics) rewrites the file once with the wider header.

wandb is offline unless ``logger.mode=online`` (an online init waits ~100 s for the server when
there is no network); ``WANDB_MODE=disabled`` in the environment (tests) always wins. A resumed
run re-attaches to the same wandb run id, kept in the checkpoint.
"""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

__all__ = ["CSVWriter", "RunLogger", "WANDB_MODES", "make_logger"]

WANDB_MODES = ("offline", "online", "disabled")


def _cell(v: Any) -> Any:
    """NaN / inf / None -> empty cell; floats with 7 significant digits."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.7g}" if isinstance(v, float) else v


class CSVWriter:
    """Appends rows (dicts) to ``path``; the ``iteration`` column orders them.

    Args:
        path: the CSV file (created on the first row).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.fields: list[str] = []
        if self.path.exists():
            with self.path.open(newline="") as f:
                self.fields = list(csv.DictReader(f).fieldnames or [])

    def rows(self) -> list[dict[str, str]]:
        """Complete rows on disk (a half-written last line is skipped)."""
        if not self.path.exists():
            return []
        with self.path.open(newline="") as f:
            return [r for r in csv.DictReader(f) if None not in r.values() and None not in r]

    def truncate(self, last_iteration: int) -> int:
        """Keeps the complete rows with ``iteration <= last_iteration``; returns how many remain."""
        keep = []
        for r in self.rows():
            try:
                if int(r["iteration"]) <= last_iteration:
                    keep.append(r)
            except (KeyError, ValueError):
                continue
        self._rewrite(keep, self.fields)
        return len(keep)

    def write(self, row: Mapping[str, Any]) -> None:
        """Appends ``row``; a new column rewrites the file once with the wider header."""
        new = [k for k in row if k not in self.fields]
        if new or not self.path.exists():
            self._rewrite(self.rows(), self.fields + new)
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.fields, restval="").writerow({k: _cell(v) for k, v in row.items()})

    def _rewrite(self, rows: list[dict[str, Any]], fields: list[str]) -> None:
        self.fields = list(fields)
        if not self.fields and not rows:
            self.path.unlink(missing_ok=True)
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, restval="", extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)


class RunLogger:
    """Fans one metrics row out to the CSV writer and/or a wandb run.

    Args:
        csv_path: CSV file, or None for no CSV.
        wandb_run: an initialised ``wandb`` run, or None.
    """

    def __init__(self, csv_path: str | Path | None = None, wandb_run: Any = None) -> None:
        self.csv = CSVWriter(csv_path) if csv_path is not None else None
        self.wandb = wandb_run

    def log(self, row: Mapping[str, Any], step: int) -> None:
        """Writes ``row`` (plain numbers) for iteration ``step``."""
        if self.csv is not None:
            self.csv.write(row)
        if self.wandb is not None:
            self.wandb.log({k: v for k, v in row.items() if v is not None}, step=int(step))

    def truncate(self, last_iteration: int) -> None:
        """Resume: forget the rows logged after ``last_iteration`` (wandb ignores steps it already has)."""
        if self.csv is not None:
            self.csv.truncate(last_iteration)

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps to continue this log: the CSV row count and the wandb run id."""
        return {
            "csv_rows": len(self.csv.rows()) if self.csv is not None else 0,
            "wandb_id": getattr(self.wandb, "id", None),
        }

    def close(self) -> None:
        """Finishes the wandb run (the CSV is flushed on every row)."""
        if self.wandb is not None:
            self.wandb.finish()
            self.wandb = None


def make_logger(
    logger_cfg: DictConfig | Mapping[str, Any],
    run_dir: str | Path,
    config: DictConfig | Mapping[str, Any] | None = None,
    state: Mapping[str, Any] | None = None,
) -> RunLogger:
    """Builds the run logger from the ``logger`` node (the builder conf/logger/*.yaml target).

    Args:
        logger_cfg: ``csv`` (bool), ``wandb`` (bool) and, for wandb, ``project``, ``entity``,
            ``mode`` (offline | online | disabled), ``group``, ``tags``.
        run_dir: the run folder: the CSV is ``<run_dir>/train.csv``, wandb files go under it.
        config: the composed config, sent to wandb.
        state: a checkpoint's ``logger`` entry (:meth:`RunLogger.state`) to resume the wandb run.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    csv_path = run_dir / "train.csv" if logger_cfg.get("csv", True) else None
    run = None
    if logger_cfg.get("wandb", False):
        mode = str(logger_cfg.get("mode", "offline"))
        if mode not in WANDB_MODES:
            raise ValueError(f"logger.mode={mode!r}: allowed: {', '.join(WANDB_MODES)}")
        if os.environ.get("WANDB_MODE") == "disabled":
            mode = "disabled"
        try:
            import wandb
        except ImportError as err:  # optional extra
            raise ImportError("logger=wandb needs wandb: pip install 'navidiff[wandb]'") from err
        cfg_dict = OmegaConf.to_container(config, resolve=True) if isinstance(config, DictConfig) else config
        run_id = (state or {}).get("wandb_id")
        tags = logger_cfg.get("tags")
        run = wandb.init(
            project=str(logger_cfg.get("project", "navidiff")),
            entity=logger_cfg.get("entity"),
            group=logger_cfg.get("group"),
            tags=list(tags) if tags else None,
            name=run_dir.name if run_dir.name else None,
            dir=str(run_dir),
            mode=mode,
            config=cfg_dict,
            id=run_id,
            resume="allow" if run_id else None,
        )
    return RunLogger(csv_path, run)
