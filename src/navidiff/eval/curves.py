"""Learning curves of training runs: validation metrics against frames, seeds of a method as one band.

A run folder's curve is read from its ``train.csv`` (docs/training.md, *Logged columns*); a pipeline
(``experiment=navidiff``) is its ``pretrain/`` stage followed by the folder's own stage, the second
stage's frames shifted by the first stage's last frame count (``stage_frames`` marks the boundary).
Rows without a validation (``val_*`` empty) are skipped for the validation columns; ``success_rate``
(the training episodes that ended in the batch) is kept on every row.

Runs of one method (``experiment_name`` of the run's ``config.yaml``, else the parent folder's name)
merge into one band: on the union of their frame counts, each seed's curve is linearly interpolated
(only inside its own frame range), and the band is the mean with the min-max over the seeds present.
`plateau_frames` reads where a mean curve flattens: the first frame count from which no later point
is better by more than ``tol``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import yaml

from navidiff.eval.report import train_log

__all__ = ["CURVE_COLUMNS", "GROUP_BY", "band", "group_runs", "load_curve", "plateau_frames", "plot_curves"]

CURVE_COLUMNS = ("val_success_rate", "val_collision_rate", "val_social_score", "success_rate")
GROUP_BY = ("experiment", "folder")  # what makes runs seeds of one method


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _read_stage(folder: Path, columns: Sequence[str]) -> dict[str, np.ndarray] | None:
    rows = train_log(folder)
    if not rows:
        return None
    out = {"frames": np.array([_number(r.get("frames")) for r in rows]),
           "wall_seconds": np.array([_number(r.get("wall_seconds")) for r in rows])}
    for c in columns:
        out[c] = np.array([_number(r.get(c)) for r in rows])
    return out


def _method(run_dir: Path) -> str:
    conf = run_dir / "config.yaml"
    if conf.exists():
        name = (yaml.safe_load(conf.read_text()) or {}).get("experiment_name")
        if name:
            return str(name)
    return run_dir.parent.name or run_dir.name


def load_curve(run_dir: str | Path, columns: Sequence[str] = CURVE_COLUMNS, group_by: str = "experiment") -> dict[str, Any]:
    """One run folder -> ``{"run", "method", "frames", "wall_seconds", "stage_frames", <column>: array}``.

    ``method`` is config.yaml's ``experiment_name`` (``group_by="experiment"``) or the name of the folder
    above the run folder (``"folder"``: ``outputs/x/navistar_lr3e-4/seed0`` -> ``navistar_lr3e-4``), for runs
    of one experiment under different overrides. Raises naming the folder when neither it nor its
    ``pretrain/`` holds a non-empty ``train.csv``.
    """
    if group_by not in GROUP_BY:
        raise ValueError(f"group_by={group_by!r}: allowed: {', '.join(GROUP_BY)}")
    run_dir = Path(run_dir)
    stages = [s for s in (_read_stage(run_dir / "pretrain", columns), _read_stage(run_dir, columns)) if s is not None]
    if not stages:
        raise FileNotFoundError(f"{run_dir}: no train.csv (nor pretrain/train.csv) with rows; is it a training run folder?")
    offset, seconds, bounds, parts = 0.0, 0.0, [], []
    for s in stages:
        parts.append({**s, "frames": s["frames"] + offset, "wall_seconds": s["wall_seconds"] + seconds})
        offset, seconds = parts[-1]["frames"][-1], parts[-1]["wall_seconds"][-1]
        bounds.append(float(offset))
    curve = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    method = _method(run_dir) if group_by == "experiment" else (run_dir.absolute().parent.name or run_dir.name)
    return {"run": str(run_dir), "method": method, "stage_frames": bounds[:-1], **curve}


def group_runs(curves: Iterable[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Curves by method, in the order the methods first appear."""
    out: dict[str, list[dict[str, Any]]] = {}
    for c in curves:
        out.setdefault(c["method"], []).append(c)
    return out


def band(curves: Sequence[dict[str, Any]], column: str) -> dict[str, np.ndarray]:
    """Seeds of one method -> ``frames`` (union grid), ``mean``, ``low``, ``high`` (min / max), ``count``.

    Each curve contributes where it has a value (validation rows only for ``val_*``), interpolated
    linearly between its own points and never extrapolated beyond them.
    """
    pts = []
    for c in curves:
        ok = ~np.isnan(c[column])
        if ok.any():
            pts.append((c["frames"][ok], c[column][ok]))
    if not pts:
        empty = np.zeros(0)
        return {"frames": empty, "mean": empty, "low": empty, "high": empty, "count": empty}
    grid = np.unique(np.concatenate([f for f, _ in pts]))
    values = np.full((len(pts), grid.size), np.nan)
    for i, (f, v) in enumerate(pts):
        inside = (grid >= f[0]) & (grid <= f[-1])
        values[i, inside] = np.interp(grid[inside], f, v)
    count = (~np.isnan(values)).sum(0)
    with np.errstate(all="ignore"):
        return {"frames": grid, "mean": np.nanmean(values, 0), "low": np.nanmin(values, 0),
                "high": np.nanmax(values, 0), "count": count}


def plateau_frames(frames: np.ndarray, values: np.ndarray, tol: float = 0.02) -> float:
    """The first frame count from which no later value exceeds the current one by more than ``tol``
    (NaN for an empty curve): where a (mean) learning curve has flattened to within ``tol``."""
    ok = ~np.isnan(values)
    frames, values = np.asarray(frames)[ok], np.asarray(values)[ok]
    if values.size == 0:
        return math.nan
    best_after = np.maximum.accumulate(values[::-1])[::-1]
    flat = np.nonzero(best_after - values <= tol)[0]
    return float(frames[flat[0]])


_TITLES = {"val_success_rate": "validation success rate", "val_collision_rate": "validation collision rate",
           "val_social_score": "validation social score", "success_rate": "training success rate (batch episodes)"}


def plot_curves(groups: dict[str, list[dict[str, Any]]], path: str | Path,
                columns: Sequence[str] = CURVE_COLUMNS, dpi: int = 100) -> Path:
    """One panel per column, one line (mean) and band (min-max over seeds) per method; writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(columns), figsize=(4.2 * len(columns), 3.6), squeeze=False)
    for ax, col in zip(axes[0], columns):
        for i, (method, curves) in enumerate(groups.items()):
            b = band(curves, col)
            if not b["frames"].size:
                continue
            colour = f"C{i % 10}"
            ax.plot(b["frames"], b["mean"], color=colour, label=f"{method} ({len(curves)} seeds)")
            ax.fill_between(b["frames"], b["low"], b["high"], color=colour, alpha=0.2, linewidth=0)
            for stage in sorted({s for c in curves for s in c["stage_frames"]}):
                ax.axvline(stage, color=colour, linestyle=":", linewidth=1)
        ax.set_title(_TITLES.get(col, col), fontsize=10)
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower right")
    fig.suptitle("learning curves: mean over seeds, band = min-max over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
