"""Learning curves of training runs: validation success / collision / social score against frames.

    python recipes/curves.py RUN_DIR [RUN_DIR ...] [--out curves.png] [--tol 0.02]
    python recipes/curves.py outputs/table1/*/seed*              # -> outputs/table1/curves.png (+ curves.csv)

Each argument is a training run folder (its train.csv; a pipeline's pretrain/ stage first). Seeds of
one method (config.yaml's experiment_name) are drawn as one band: the mean over seeds with the
min-max over seeds. Without --out the figure goes to the runs' common folder (beside the table.md of
recipes/table.py), as curves.png, with the band values in curves.csv beside it. --group-by folder
groups runs by the folder above each run folder instead (one experiment under several overrides). One JSON line per
method says its seeds, last frames, final and best mean validation success and where the mean
curve flattened (`navidiff.eval.curves.plateau_frames`: from there no later validation is better
by more than --tol).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
from pathlib import Path

from navidiff.eval.curves import CURVE_COLUMNS, GROUP_BY, band, group_runs, load_curve, plateau_frames, plot_curves


def default_out(runs: list[str]) -> Path:
    """``curves.png`` in the common folder of the runs' method folders (``outputs/table1`` for its runs)."""
    parents = [str(Path(r).resolve().parent.parent if Path(r).name.startswith("seed") else Path(r).resolve().parent)
               for r in runs]
    return Path(os.path.commonpath(parents)) / "curves.png"


def _round(x: float, nd: int = 4) -> float | None:
    return None if math.isnan(x) else round(float(x), nd)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="training run folders (train.csv)")
    p.add_argument("--out", type=Path, default=None, help="figure path (default: <common folder>/curves.png)")
    p.add_argument("--tol", type=float, default=0.02, help="flattening tolerance of the mean validation success")
    p.add_argument("--group-by", choices=GROUP_BY, default="experiment",
                   help="seeds of one method: same config.yaml experiment_name, or same parent folder")
    a = p.parse_args(argv)
    if not a.tol >= 0:
        raise SystemExit(f"--tol={a.tol}: must be >= 0")
    groups = group_runs(load_curve(r, group_by=a.group_by) for r in a.runs)
    out = a.out or default_out(a.runs)
    print(f"curves: {plot_curves(groups, out)}")
    rows = []
    for method, curves in groups.items():
        b = band(curves, "val_success_rate")
        for col in CURVE_COLUMNS:
            cb = band(curves, col)
            rows += [{"method": method, "column": col, "frames": int(f), "mean": _round(m), "low": _round(lo),
                      "high": _round(hi), "seeds": int(n)}
                     for f, m, lo, hi, n in zip(cb["frames"], cb["mean"], cb["low"], cb["high"], cb["count"])]
        full = b["count"] == len(curves)  # points every seed reached
        print(json.dumps({
            "method": method, "seeds": len(curves), "frames_last": [int(c["frames"][-1]) for c in curves],
            "final_val_success_mean": _round(b["mean"][full][-1]) if full.any() else None,
            "best_val_success_mean": _round(b["mean"][full].max()) if full.any() else None,
            "plateau_frames": _round(plateau_frames(b["frames"][full], b["mean"][full], a.tol), 0) if full.any() else None,
            "tol": a.tol,
        }), flush=True)
    table = out.with_suffix(".csv")
    with table.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["method", "column", "frames", "mean", "low", "high", "seeds"])
        w.writeheader()
        w.writerows(rows)
    print(f"bands: {table}")


if __name__ == "__main__":
    main()
