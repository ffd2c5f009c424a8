"""Learning curves (navidiff.eval.curves, recipes/curves.py): hand-made logs with hand-computed bands, stage
offsets of a pipeline, the flattening rule, and the recipe on two tiny real training runs."""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from navidiff.eval.curves import band, group_runs, load_curve, plateau_frames

from conftest import REPO_ROOT

COLUMNS = ["iteration", "frames", "wall_seconds", "success_rate", "val_success_rate", "val_collision_rate",
           "val_social_score"]


def _log(folder: Path, rows: list[dict], name: str | None = "navistar") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "train.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    if name:
        (folder / "config.yaml").write_text(f"experiment_name: {name}\n")
    return folder


def _row(it: int, frames: int, val: float | None = None, train: float = 0.5) -> dict:
    return {"iteration": it, "frames": frames, "wall_seconds": 10.0 * it, "success_rate": train,
            "val_success_rate": "" if val is None else val, "val_collision_rate": "" if val is None else 1 - val,
            "val_social_score": ""}


def test_band_is_mean_min_max_over_seeds_without_extrapolation(tmp_path) -> None:
    a = _log(tmp_path / "navistar" / "seed0", [_row(1, 100, 0.2), _row(2, 200), _row(3, 300, 0.6)])
    b = _log(tmp_path / "navistar" / "seed1", [_row(1, 100, 0.4), _row(2, 200, 0.5), _row(3, 300, 0.9),
                                               _row(4, 400, 1.0)])
    groups = group_runs([load_curve(a), load_curve(b)])
    assert list(groups) == ["navistar"] and len(groups["navistar"]) == 2
    got = band(groups["navistar"], "val_success_rate")
    np.testing.assert_array_equal(got["frames"], [100, 200, 300, 400])
    # seed 0 at 200 frames: interpolated (0.2 + 0.6) / 2 = 0.4; at 400 frames seed 0 has no value
    np.testing.assert_allclose(got["mean"], [0.3, 0.45, 0.75, 1.0])
    np.testing.assert_allclose(got["low"], [0.2, 0.4, 0.6, 1.0])
    np.testing.assert_allclose(got["high"], [0.4, 0.5, 0.9, 1.0])
    np.testing.assert_array_equal(got["count"], [2, 2, 2, 1])
    assert band(groups["navistar"], "val_social_score")["frames"].size == 0  # never logged


def test_pipeline_stage_follows_its_pretraining(tmp_path) -> None:
    run = tmp_path / "navidiff" / "seed0"
    _log(run / "pretrain", [_row(1, 100, 0.5), _row(2, 200, 0.7)], name=None)
    _log(run, [_row(1, 50, 0.8), _row(2, 100, 0.9)], name="navidiff")
    curve = load_curve(run)
    assert curve["method"] == "navidiff" and curve["stage_frames"] == [200.0]
    np.testing.assert_array_equal(curve["frames"], [100, 200, 250, 300])
    np.testing.assert_array_equal(curve["wall_seconds"], [10, 20, 30, 40])
    np.testing.assert_array_equal(curve["val_success_rate"], [0.5, 0.7, 0.8, 0.9])
    with pytest.raises(FileNotFoundError, match="no train.csv"):
        load_curve(tmp_path / "empty")
    assert load_curve(run, group_by="folder")["method"] == "navidiff"  # the folder above seed0
    other = _log(tmp_path / "navidiff_lr3e-4" / "seed0", [_row(1, 100, 0.1)], name="navidiff")
    assert load_curve(other)["method"] == "navidiff" and load_curve(other, group_by="folder")["method"] == "navidiff_lr3e-4"
    with pytest.raises(ValueError, match="group_by='seed'"):
        load_curve(run, group_by="seed")


def test_plateau_is_where_no_later_point_is_better_by_more_than_tol() -> None:
    frames = np.array([1, 2, 3, 4, 5, 6])
    values = np.array([0.1, 0.5, 0.85, 0.88, 0.86, 0.87])
    assert plateau_frames(frames, values, tol=0.02) == 4  # at 3: 0.85, best later 0.88 (+0.03 > tol); at 4: flat
    assert plateau_frames(frames, values, tol=0.05) == 3  # +0.03 <= 0.05
    assert plateau_frames(frames, values, tol=0.0) == 4
    assert plateau_frames(frames, np.array([0.2, math.nan, 0.9, math.nan, 0.95, 0.96]), tol=0.02) == 5
    assert math.isnan(plateau_frames(frames[:0], values[:0]))


def test_curves_recipe_on_two_tiny_runs(tmp_path) -> None:
    env = {"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"}
    for seed in (0, 1):
        out = subprocess.run(
            [sys.executable, "recipes/train.py", "experiment=demo", "env=tiny", "env.num_humans=3",
             "algo.num_envs=4", "algo.rollout_steps=5", "algo.total_frames=60", "train.eval_every=1",
             "train.eval_episodes=3", "train.final_eval=false", "train.progress=false", f"seed={seed}",
             f"output_dir={tmp_path}"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, env=env)
        assert out.returncode == 0, out.stderr[-3000:]
    runs = [str(tmp_path / "demo" / f"seed{s}") for s in (0, 1)]
    out = subprocess.run([sys.executable, "recipes/curves.py", *runs], cwd=REPO_ROOT, capture_output=True,
                         text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    png = tmp_path / "curves.png"  # the runs' common folder, beside a table.md of recipes/table.py
    assert f"curves: {png}" in out.stdout and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (line,) = [json.loads(x) for x in out.stdout.splitlines() if x.startswith("{")]
    assert line["method"] == "demo" and line["seeds"] == 2 and line["frames_last"] == [60, 60]
    with (tmp_path / "curves.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["column"] == "val_success_rate"]
    assert [int(r["frames"]) for r in rows] == [20, 40, 60]  # 3 iterations of 20 frames, validated each
    assert all(r["seeds"] == "2" for r in rows)
    means = [float(r["mean"]) for r in rows]
    assert line["final_val_success_mean"] == pytest.approx(means[-1], abs=1e-4)
    assert line["best_val_success_mean"] == pytest.approx(max(means), abs=1e-4)
