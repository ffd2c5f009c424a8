"""Figures from a small hand-made record (no env): valid files and what they show."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
import torch
from matplotlib import animation
from PIL import Image, ImageSequence

from navidiff import keys
from navidiff.eval.render import animate_episode, bar_chart, collision_point, draw_episode, plot_episode

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
STEPS = 7  # the head-on collision happens within step 6 -> 7


def _record() -> dict[str, torch.Tensor]:
    """Two identical episodes of 8 frames (robot up the y axis, human 0 down it, human 1 crossing
    at y = 1.5, a static obstacle at (2, -1)); episode 0 ends in a collision at step 7, episode 1
    is labelled a success at the same step."""
    k = torch.arange(9, dtype=torch.float32)
    robot = torch.stack((torch.zeros(9), -2 + 0.25 * k), -1)
    human0 = torch.stack((torch.zeros(9), 2 - 0.25 * k), -1)
    human1 = torch.stack((0.25 * k, torch.full((9,), 1.5)), -1)
    static = torch.tensor([2.0, -1.0]).expand(9, 2)
    agents = torch.stack((human0, human1, static), 1)  # (T+1, N, 2)
    b = 2
    return {
        "robot": robot.expand(b, 9, 2).clone(),
        "agents": agents.expand(b, 9, 3, 2).clone(),
        "agent_radius": torch.tensor([[0.3, 0.3, 0.4]] * b),
        "agent_mask": torch.ones(b, 3, dtype=torch.bool),
        "agent_is_static": torch.tensor([[False, False, True]] * b),
        "goal": torch.tensor([[0.0, 2.0]] * b),
        "robot_radius": torch.full((b,), 0.3),
        "event": torch.tensor([keys.EVENT_COLLISION, keys.EVENT_SUCCESS]),
        "steps": torch.tensor([STEPS, STEPS]),
    }


def _png(path: Path) -> np.ndarray:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 5000
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _gif_frames(path: Path) -> list[np.ndarray]:
    data = path.read_bytes()
    assert data[:6] in (b"GIF87a", b"GIF89a") and len(data) > 5000
    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")).astype(int) for f in ImageSequence.Iterator(im)]


def _red(img: np.ndarray) -> np.ndarray:
    return (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] < 60)


def test_collision_point_head_on() -> None:
    rec = _record()
    # At frame 7 the centres are 0.5 apart (robot y = -0.25, human y = 0.25): overlap 0.1, contact at 0.
    np.testing.assert_allclose(collision_point(rec, 0), [0.0, 0.0], atol=1e-6)
    assert collision_point(rec, 1) is None


def test_plot_episode_writes_png_and_marks_collision(tmp_path: Path) -> None:
    rec = _record()
    col = _png(plot_episode(rec, 0, tmp_path / "col.png", title="same title", time_step=0.25))
    ok = _png(plot_episode(rec, 1, tmp_path / "ok.png", title="same title", time_step=0.25))
    assert col.shape == ok.shape and (col != ok).any()
    # Locate the X in pixels by drawing both episodes on identical axes.
    crops = []
    for index in (0, 1):
        fig, ax = plt.subplots(figsize=(6, 6))
        info = draw_episode(ax, rec, index, time_step=0.25)
        fig.canvas.draw()
        x, y = ax.transData.transform((0.0, 0.0))
        fig.savefig(tmp_path / f"draw{index}.png", dpi=fig.dpi)
        plt.close(fig)
        img = _png(tmp_path / f"draw{index}.png")
        row, colm = int(round(img.shape[0] - y)), int(round(x))
        crops.append(img[row - 8 : row + 9, colm - 8 : colm + 9])
        assert (info["collision"] is None) == (index == 1)
    assert _red(crops[0]).sum() > 40  # the red X at the contact point
    assert _red(crops[1]).sum() == 0  # nothing red there for the success
    assert (crops[0] != crops[1]).any()


def test_absent_humans_are_not_drawn(tmp_path: Path) -> None:
    """A human absent at every frame (agent_mask_t) draws exactly like a padded slot."""
    rec = _record()
    gone = dict(rec, agent_mask_t=torch.ones(2, 9, 3, dtype=torch.bool))
    gone["agent_mask_t"][:, :, 1] = False
    padded = dict(rec, agent_mask=rec["agent_mask"].clone())
    padded["agent_mask"][:, 1] = False
    a = _png(plot_episode(gone, 0, tmp_path / "gone.png"))
    b = _png(plot_episode(padded, 0, tmp_path / "padded.png"))
    c = _png(plot_episode(rec, 0, tmp_path / "all.png"))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_animate_gif_frame_count_and_presence(tmp_path: Path) -> None:
    rec = _record()
    frames = _gif_frames(animate_episode(rec, 0, tmp_path / "ep.gif", time_step=0.25))
    assert len(frames) == STEPS + 1
    assert _red(frames[-1]).sum() > 20 and _red(frames[0]).sum() == 0  # X only on the collision frame
    sub = _gif_frames(animate_episode(rec, 0, tmp_path / "sub.gif", every=3))
    assert len(sub) == 4  # frames 0, 3, 6 and the last one, 7
    with Image.open(tmp_path / "ep.gif") as im:
        assert im.info["duration"] == 250  # real time: 1 / time_step fps
    animate_episode(dict(rec, dt=0.5), 0, tmp_path / "slow.gif")  # the record's dt sets the time base
    with Image.open(tmp_path / "slow.gif") as im:
        assert im.info["duration"] == 500 and im.n_frames == STEPS + 1
    # Human 1 appears at frame 4: before that the frames match a record without it.
    late = dict(rec, agent_mask_t=torch.ones(2, 9, 3, dtype=torch.bool))
    late["agent_mask_t"][:, :4, 1] = False
    padded = dict(rec, agent_mask=rec["agent_mask"].clone())
    padded["agent_mask"][:, 1] = False
    f_late = _gif_frames(animate_episode(late, 0, tmp_path / "late.gif"))
    f_pad = _gif_frames(animate_episode(padded, 0, tmp_path / "pad.gif"))
    assert np.array_equal(f_late[0], f_pad[0]) and np.array_equal(f_late[3], f_pad[3])
    assert not np.array_equal(f_late[5], f_pad[5])


def test_animate_mp4_needs_ffmpeg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = _record()
    with pytest.raises(ValueError, match="'.avi'"):
        animate_episode(rec, 0, tmp_path / "ep.avi")
    if animation.writers.is_available("ffmpeg"):
        path = animate_episode(rec, 0, tmp_path / "ep.mp4")
        assert path.stat().st_size > 1000
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(RuntimeError, match="ffmpeg"):
        animate_episode(rec, 0, tmp_path / "ep2.mp4")
    assert not (tmp_path / "ep2.mp4").exists()


RESULTS = {
    "orca": dict(success_rate=0.4, collision_rate=0.5, timeout_rate=0.1, social_score=30.0),
    "linear": dict(success_rate=0.2, collision_rate=0.8, timeout_rate=0.0, social_score=12.5),
}


def test_bar_chart_writes_png_and_draws_intervals(tmp_path: Path) -> None:
    plain = _png(bar_chart(RESULTS, tmp_path / "plain.png"))
    with_ci = {k: dict(v) for k, v in RESULTS.items()}
    with_ci["orca"].update(success_rate_ci=[0.35, 0.46], social_score_ci=[26.0, 33.0])
    ci = _png(bar_chart(with_ci, tmp_path / "ci.png"))
    assert plain.shape == ci.shape and (plain != ci).any()


def test_bar_chart_errors(tmp_path: Path) -> None:
    missing = {"orca": {k: v for k, v in RESULTS["orca"].items() if k != "timeout_rate"}}
    with pytest.raises(KeyError, match="'orca' has no metric 'timeout_rate'"):
        bar_chart(missing, tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"success_rate=40.0: expected a value in \[0, 1.0\]"):
        bar_chart({"orca": dict(RESULTS["orca"], success_rate=40.0)}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="does not contain"):
        bar_chart({"orca": dict(RESULTS["orca"], social_score_ci=[31.0, 35.0])}, tmp_path / "x.png")
    with pytest.raises(ValueError, match="empty"):
        bar_chart({}, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
