"""Figures of recorded episodes and of evaluation results (matplotlib, headless).

Episode figures read a :func:`navidiff.eval.rollout.rollout_events` record: ``robot`` (B, T+1, 2),
``agents`` (B, T+1, N, 2), ``agent_radius``, ``agent_mask``, ``agent_is_static`` (B, N), ``goal``
(B, 2), ``robot_radius``, ``event``, ``steps`` (B,), and optionally ``agent_mask_t`` (B, T+1, N)
(when present it replaces ``agent_mask``: a human is drawn only at the frames where it is present,
as in replayed crowds) and ``dt`` or ``time_step`` (a float or scalar tensor, s). Frames ``0 .. steps`` of an episode are drawn; frame ``k`` is at time
``k * time_step``.

- :func:`plot_episode`: trajectory PNG (the NaviDIFF paper's Fig. 4): trails coloured by time with
  a colour bar, bodies to scale every ``marker_every`` frames, times in seconds at a few of them,
  the goal, static obstacles and, for a collision, a red X at the contact point.
- :func:`animate_episode`: GIF (Pillow) or MP4 (ffmpeg, when installed) of the episode.
- :func:`bar_chart`: success / collision / timeout rate and social score per policy (Fig. 3).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from navidiff import keys  # noqa: E402

__all__ = ["RATE_KEYS", "animate_episode", "bar_chart", "collision_point", "draw_episode", "plot_episode"]

DEFAULT_TIME_STEP = 0.25  # s, used only when neither the caller nor the record gives time_step
RATE_KEYS = ("success_rate", "collision_rate", "timeout_rate")
_RATE_STYLE = {"success_rate": ("success", "#2ca02c"), "collision_rate": ("collision", "#d62728"),
               "timeout_rate": ("timeout", "#ff7f0e")}
_X_STYLE = dict(marker="X", color="red", markeredgecolor="white", markersize=16, linestyle="none", zorder=10)


def _np(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def _episode(record: Mapping[str, Any], index: int, time_step: float | None) -> dict[str, Any]:
    """Numpy view of episode ``index``: frames ``0..steps`` and the per-frame presence (T1, N)."""
    t1 = int(_np(record["steps"])[index]) + 1
    if "agent_mask_t" in record:  # per-frame presence wins over the (last-state) agent_mask
        present = _np(record["agent_mask_t"])[index, :t1].astype(bool)
    else:
        mask = _np(record["agent_mask"])[index].astype(bool)
        present = np.broadcast_to(mask, (t1, mask.shape[0])).copy()
    for name in ("time_step", "dt"):
        if time_step is None and name in record:
            time_step = float(_np(record[name]).reshape(-1)[0])
    time_step = DEFAULT_TIME_STEP if time_step is None else time_step
    return {
        "robot": _np(record["robot"])[index, :t1],
        "agents": _np(record["agents"])[index, :t1],
        "present": present,
        "static": _np(record["agent_is_static"])[index].astype(bool) & present.any(0),
        "radius": _np(record["agent_radius"])[index],
        "goal": _np(record["goal"])[index],
        "robot_radius": float(_np(record["robot_radius"])[index]),
        "event": int(_np(record["event"])[index]),
        "dt": float(time_step),
        "t1": t1,
    }


def collision_point(record: Mapping[str, Any], index: int) -> np.ndarray | None:
    """Contact point of episode ``index``'s collision, ``None`` unless its event is a collision.

    Both bodies move linearly over the last step (frames ``steps-1 -> steps``, as the swept check
    assumes); the agent with the smallest boundary distance over the step is the one hit and the
    point is midway between the two boundaries at the closest approach. Returns (2,) metres.
    """
    ep = _episode(record, index, None)
    if ep["event"] != keys.EVENT_COLLISION:
        return None
    k = ep["t1"] - 1
    j0 = max(k - 1, 0)
    who = ep["present"][k] & ep["present"][j0]
    if not who.any():
        return ep["robot"][k]
    r0, r1 = ep["robot"][j0], ep["robot"][k]
    rel0 = ep["agents"][j0] - r0  # (N, 2)
    drel = (ep["agents"][k] - ep["agents"][j0]) - (r1 - r0)
    u = np.clip(-(rel0 * drel).sum(-1) / np.maximum((drel * drel).sum(-1), 1e-12), 0.0, 1.0)
    rel = rel0 + u[:, None] * drel
    gap = np.linalg.norm(rel, axis=-1) - ep["robot_radius"] - ep["radius"]
    j = int(np.argmin(np.where(who, gap, np.inf)))
    centre = r0 + u[j] * (r1 - r0)
    unit = rel[j] / max(float(np.linalg.norm(rel[j])), 1e-12)
    return centre + unit * (ep["robot_radius"] + 0.5 * gap[j])


def _bounds(ep: dict[str, Any], margin: float = 1.0) -> tuple[tuple[float, float], tuple[float, float]]:
    """Square axis limits holding the robot, its goal and every present agent."""
    pts = [ep["robot"], ep["goal"][None]]
    if ep["present"].any():
        pts.append(ep["agents"][ep["present"]])
    pts = np.concatenate(pts, 0)
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


def _time_trail(
    ax: Axes, xy: np.ndarray, ok: np.ndarray, t: np.ndarray, norm: Any, cmap: Any, lw: float, zorder: float = 3
) -> None:
    """Line through the present frames ``xy[ok]``, each segment coloured by its start time."""
    seg_ok = ok[:-1] & ok[1:]
    if not seg_ok.any():
        return
    segs = np.stack((xy[:-1], xy[1:]), 1)[seg_ok]
    ax.add_collection(LineCollection(segs, colors=cmap(norm(t[:-1][seg_ok])), linewidths=lw, zorder=zorder))


def draw_episode(
    ax: Axes,
    record: Mapping[str, Any],
    index: int,
    *,
    time_step: float | None = None,
    marker_every: int = 4,
    n_labels: int = 5,
    cmap: str = "viridis",
) -> dict[str, Any]:
    """Draws the trajectory figure of episode ``index`` into ``ax`` (see :func:`plot_episode`).

    Returns:
        ``{"mappable": ScalarMappable of the time colours, "collision": (2,) point or None}``.
    """
    ep = _episode(record, index, time_step)
    t1, dt, present = ep["t1"], ep["dt"], ep["present"]
    times = np.arange(t1) * dt
    norm = plt.Normalize(0.0, max(times[-1], dt))
    cm = plt.get_cmap(cmap)
    every = max(int(marker_every), 1)
    marks = np.unique(np.r_[np.arange(0, t1, every), t1 - 1])
    labelled = set(marks[np.unique(np.linspace(0, len(marks) - 1, max(n_labels, 2)).round().astype(int))])
    moving = np.flatnonzero(present.any(0) & ~ep["static"])
    for j in np.flatnonzero(ep["static"] & present.any(0)):
        at = ep["agents"][int(np.argmax(present[:, j])), j]
        ax.add_patch(plt.Circle(at, ep["radius"][j], facecolor="0.6", edgecolor="0.2", hatch="///", zorder=2))
    for j in moving:
        _time_trail(ax, ep["agents"][:, j], present[:, j], times, norm, cm, 1.2)
        for k in marks[present[marks, j]]:
            ax.add_patch(plt.Circle(ep["agents"][k, j], ep["radius"][j], facecolor=cm(norm(times[k])),
                                    edgecolor=cm(norm(times[k])), alpha=0.35, lw=0.8, zorder=3))
        last = int(np.flatnonzero(present[:, j])[-1])
        ax.add_patch(plt.Circle(ep["agents"][last, j], ep["radius"][j], fill=False, edgecolor="0.25", lw=1, zorder=4))
        ax.text(*ep["agents"][last, j], str(j), fontsize=7, ha="center", va="center", zorder=5)
    robot = ep["robot"]
    ax.plot(robot[:, 0], robot[:, 1], "-", color="black", lw=4.2, zorder=5, solid_capstyle="round")
    _time_trail(ax, robot, np.ones(t1, dtype=bool), times, norm, cm, 2.6, zorder=6)
    for k in marks:
        ax.add_patch(plt.Circle(robot[k], ep["robot_radius"], facecolor=cm(norm(times[k])), edgecolor="black",
                                alpha=0.6, lw=1.2, zorder=7))
        if k in labelled:
            label = f"{times[k]:.2f}".rstrip("0").rstrip(".") + "s"
            ax.annotate(label, robot[k], xytext=(7, 7), textcoords="offset points", fontsize=8, zorder=9,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="0.5", lw=0.5, alpha=0.85))
    goal = ep["goal"]
    ax.add_patch(plt.Circle(goal, ep["robot_radius"], fill=False, linestyle="--", edgecolor="0.3", zorder=4))
    ax.plot(*goal, marker="*", color="gold", markeredgecolor="black", markersize=18, linestyle="none", zorder=8)
    point = collision_point(record, index)
    if point is not None:
        ax.plot(*point, **_X_STYLE)
    handles = [
        Line2D([], [], color="black", lw=3, marker="o", mfc=cm(0.5), ms=9, label="robot"),
        Line2D([], [], color=cm(0.5), lw=1.2, marker="o", mfc=cm(0.5), alpha=0.6, ms=7, label="human"),
        Line2D([], [], marker="*", color="gold", mec="black", ms=14, linestyle="none", label="goal"),
    ]
    if ep["static"].any():
        handles.append(Line2D([], [], marker="o", color="0.6", mec="0.2", ms=10, linestyle="none", label="static"))
    if point is not None:
        handles.append(Line2D([], [], **{**_X_STYLE, "markersize": 11}, label="collision"))
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    xlim, ylim = _bounds(ep)
    ax.set(xlim=xlim, ylim=ylim, aspect="equal", xlabel="x (m)", ylabel="y (m)")
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cm)
    return {"mappable": mappable, "collision": point}


def plot_episode(
    record: Mapping[str, Any],
    index: int,
    path: str | Path,
    title: str = "",
    *,
    time_step: float | None = None,
    marker_every: int = 4,
    n_labels: int = 5,
    dpi: int = 100,
) -> Path:
    """Trajectory PNG of episode ``index`` of a rollout record.

    Args:
        record: rollout record (see the module docstring), tensors or arrays, batch first.
        index: episode (env) index ``b`` in ``0 .. B-1``.
        path: output file; its suffix picks the format (``.png`` usually).
        title: figure title; default ``"episode <index>: <event>"``.
        time_step: s per frame; default the record's ``time_step`` or ``dt``, else 0.25.
        marker_every: bodies are drawn every this many frames (and at the last frame).
        n_labels: about this many robot bodies carry their time in seconds.
        dpi: resolution of the saved figure.

    Returns:
        ``path`` as a `Path`.
    """
    path = Path(path)
    fig, ax = plt.subplots(figsize=(7, 6))
    info = draw_episode(ax, record, index, time_step=time_step, marker_every=marker_every, n_labels=n_labels)
    fig.colorbar(info["mappable"], ax=ax, label="time (s)", shrink=0.85)
    event = keys.EVENT_NAMES[int(_np(record["event"])[index])]
    ax.set_title(title or f"episode {index}: {event}")
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _writer(path: Path, fps: float) -> animation.AbstractMovieWriter:
    """PillowWriter for ``.gif``, FFMpegWriter for ``.mp4`` (only when matplotlib finds ffmpeg)."""
    suffix = path.suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RuntimeError(
                f"{path}: MP4 needs the ffmpeg encoder, which matplotlib cannot find "
                "(matplotlib.animation.writers.is_available('ffmpeg') is False); install ffmpeg "
                "or write a .gif (Pillow) instead"
            )
        return animation.FFMpegWriter(fps=fps)
    raise ValueError(f"{path}: unsupported animation format {suffix!r}; allowed: '.gif', '.mp4'")


def animate_episode(
    record: Mapping[str, Any],
    index: int,
    path: str | Path,
    fps: float | None = None,
    *,
    time_step: float | None = None,
    every: int = 1,
    dpi: int = 80,
    title: str = "",
) -> Path:
    """Animation of episode ``index``: one frame per recorded frame ``0, every, 2 every, ..``.

    The last frame (``steps``) is always included, so there are ``ceil((steps + 1) / every)``
    frames, or one more when ``every`` does not divide ``steps``; ``every=1`` gives ``steps + 1``.
    Bodies are drawn to scale with their trails so far, the static obstacles, the goal, the time,
    and a red X on the last frame of a collision.

    Args:
        record, index, time_step: as in :func:`plot_episode`.
        path: ``.gif`` (Pillow) or ``.mp4`` (ffmpeg; a clear error when it is not installed).
        fps: frames per second; default real time, ``1 / (every * time_step)``.
        every: frame subsampling step (>= 1).
        dpi: resolution.
        title: title prefix; default ``"episode <index>"``.

    Returns:
        ``path`` as a `Path`.
    """
    path = Path(path)
    every = int(every)
    if every < 1:
        raise ValueError(f"every={every}: must be an integer >= 1")
    ep = _episode(record, index, time_step)
    fps = 1.0 / (every * ep["dt"]) if fps is None else float(fps)
    writer = _writer(path, fps)
    t1, present, agents = ep["t1"], ep["present"], ep["agents"]
    frames = list(range(0, t1, every)) + ([t1 - 1] if (t1 - 1) % every else [])
    fig, ax = plt.subplots(figsize=(6, 6))
    xlim, ylim = _bounds(ep)
    ax.set(xlim=xlim, ylim=ylim, aspect="equal", xlabel="x (m)", ylabel="y (m)")
    for j in np.flatnonzero(ep["static"] & present.any(0)):
        ax.add_patch(plt.Circle(agents[int(np.argmax(present[:, j])), j], ep["radius"][j],
                                facecolor="0.6", edgecolor="0.2", hatch="///"))
    ax.plot(*ep["goal"], marker="*", color="gold", markeredgecolor="black", markersize=18, linestyle="none")
    tab = plt.get_cmap("tab20")
    moving = np.flatnonzero(present.any(0) & ~ep["static"])
    trails = {j: ax.plot([], [], "-", color=tab(j % 20), lw=1, alpha=0.7)[0] for j in moving}
    bodies = {j: ax.add_patch(plt.Circle((0, 0), ep["radius"][j], color=tab(j % 20), alpha=0.7)) for j in moving}
    robot_trail = ax.plot([], [], "-", color="black", lw=2)[0]
    robot_body = ax.add_patch(plt.Circle(ep["robot"][0], ep["robot_radius"], color="black", alpha=0.8, zorder=5))
    point = collision_point(record, index)
    marker = ax.plot([], [], **_X_STYLE)[0]
    head = title or f"episode {index}"
    with writer.saving(fig, str(path), dpi):
        for k in frames:
            for j in moving:
                xy = np.where(present[: k + 1, j, None], agents[: k + 1, j], np.nan)  # gaps where absent
                trails[j].set_data(xy[:, 0], xy[:, 1])
                bodies[j].set_center(agents[k, j])
                bodies[j].set_visible(bool(present[k, j]))
            robot_trail.set_data(ep["robot"][: k + 1, 0], ep["robot"][: k + 1, 1])
            robot_body.set_center(ep["robot"][k])
            last = k == t1 - 1
            if last and point is not None:
                marker.set_data([point[0]], [point[1]])
            status = f" - {keys.EVENT_NAMES[ep['event']]}" if last else ""
            ax.set_title(f"{head}: t = {k * ep['dt']:.2f} s{status}")
            writer.grab_frame()
    plt.close(fig)
    return path


def _metric(results: Mapping[str, Mapping[str, Any]], policy: str, name: str, top: float) -> tuple[float, float, float]:
    """Value and error-bar lengths (below, above) of one metric, checked against ``[0, top]``."""
    entry = results[policy]
    if name not in entry:
        raise KeyError(f"bar_chart: policy {policy!r} has no metric {name!r}; it has {sorted(entry)}")
    value = float(entry[name])
    if not 0.0 <= value <= top:
        raise ValueError(f"bar_chart: {policy!r} {name}={value}: expected a value in [0, {top}]")
    ci = entry.get(f"{name}_ci")
    if ci is None:
        return value, 0.0, 0.0
    lo, hi = (float(c) for c in ci)
    if not lo - 1e-9 <= value <= hi + 1e-9:
        raise ValueError(f"bar_chart: {policy!r} {name}_ci=[{lo}, {hi}] does not contain {name}={value}")
    return value, max(value - lo, 0.0), max(hi - value, 0.0)


def bar_chart(results: Mapping[str, Mapping[str, Any]], path: str | Path, *, title: str = "", dpi: int = 100) -> Path:
    """Grouped bars per policy: success / collision / timeout rate (%) and social score (0-100).

    Args:
        results: policy name -> metrics with ``success_rate``, ``collision_rate``, ``timeout_rate``
            (fractions in [0, 1]) and ``social_score`` (0-100); optional ``<metric>_ci`` = [lo, hi]
            (same units) are drawn as error bars.
        path: output PNG.
        title: figure title.
        dpi: resolution.

    Returns:
        ``path`` as a `Path`. Raises ``KeyError`` naming a missing metric, ``ValueError`` for a
        value or interval out of range.
    """
    path = Path(path)
    if not results:
        raise ValueError("bar_chart: results is empty; expected {policy: {metric: value}}")
    policies = list(results)
    rates = {m: np.array([_metric(results, p, m, 1.0) for p in policies]) * 100 for m in RATE_KEYS}
    score = np.array([_metric(results, p, "social_score", 100.0) for p in policies])
    x = np.arange(len(policies))
    fig, (ax, ax_s) = plt.subplots(1, 2, figsize=(max(8.4, 3 + 1.35 * len(policies)), 4.2), width_ratios=(3, 1.4))
    width = 0.8 / len(RATE_KEYS)
    for i, m in enumerate(RATE_KEYS):
        label, colour = _RATE_STYLE[m]
        _bars(ax, x + (i - 1) * width, rates[m], width, colour, label, "%.0f")
    ax.set(ylim=(0, 112), ylabel="rate (%)", title="outcome rates")
    ax.legend(fontsize=8, loc="upper right", ncols=3)
    _bars(ax_s, x, score, 0.6, "#1f77b4", "social score", "%.1f")
    ax_s.set(ylim=(0, 105), ylabel="social score (0-100)", title="social score")
    # Many groups: slant the labels so that the narrow social-score panel stays readable.
    slant = dict(rotation=35, ha="right", fontsize=8) if len(policies) > 3 else {}
    for a in (ax, ax_s):
        a.set_xticks(x, policies, **slant)
        a.grid(axis="y", alpha=0.3)
        a.set_axisbelow(True)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _bars(ax: Axes, x: np.ndarray, vals: np.ndarray, width: float, colour: str, label: str, fmt: str) -> None:
    """Bars ``vals[:, 0]``, error bars where an interval was given, value labels above both."""
    ax.bar(x, vals[:, 0], width, color=colour, label=label)
    has_ci = vals[:, 1:].sum(1) > 0
    if has_ci.any():
        ax.errorbar(x[has_ci], vals[has_ci, 0], yerr=vals[has_ci, 1:].T, fmt="none", ecolor="black", capsize=3)
    for xi, (v, _, up) in zip(x, vals):
        ax.annotate(fmt % v, (xi, v + up), xytext=(0, 2), textcoords="offset points", ha="center", fontsize=7)
