"""Figures of recorded episodes (matplotlib, headless)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from torch import Tensor  # noqa: E402


def plot_episode(record: dict[str, Tensor], index: int, path: str | Path, title: str = "") -> Path:
    """Trajectory figure of episode ``index`` of a :func:`rollout_events` record.

    Robot in black with its goal as a star, each human a coloured trail with its final body drawn
    to scale, static obstacles as grey discs; the episode's steps bound the trails.
    """
    path = Path(path)
    steps = int(record["steps"][index]) + 1
    robot = record["robot"][index, :steps].cpu().numpy()
    agents = record["agents"][index, :steps].cpu().numpy()
    mask = record["agent_mask"][index].cpu().numpy()
    static = record["agent_is_static"][index].cpu().numpy()
    radius = record["agent_radius"][index].cpu().numpy()
    fig, ax = plt.subplots(figsize=(6, 6))
    cmap = plt.get_cmap("tab20")
    for j in range(agents.shape[1]):
        if not mask[j]:
            continue
        if static[j]:
            ax.add_patch(plt.Circle(agents[0, j], radius[j], color="0.5"))
            continue
        c = cmap(j % 20)
        ax.plot(agents[:, j, 0], agents[:, j, 1], "-", color=c, lw=1, alpha=0.8)
        ax.add_patch(plt.Circle(agents[-1, j], radius[j], fill=False, color=c))
        ax.text(*agents[-1, j], str(j), fontsize=7, ha="center", va="center")
    ax.plot(robot[:, 0], robot[:, 1], "k-", lw=2, label="robot")
    ax.add_patch(plt.Circle(robot[-1], float(record["robot_radius"][index]), color="k", alpha=0.6))
    goal = record["goal"][index].cpu().numpy()
    ax.plot(goal[0], goal[1], "r*", ms=14, label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(-11, 11)
    ax.set_ylim(-11, 11)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"episode {index}")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
