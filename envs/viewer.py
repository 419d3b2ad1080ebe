"""Top-down drawings of episodes to PNG (matplotlib, Agg backend)."""

from __future__ import annotations

import numpy as np

__all__ = ["draw_episode"]


def draw_episode(path, occupancy, res, robot, humans=None, human_valid=None, goal=None,
                 robot_radius=0.25, human_radius=0.3, title=None, extra=None):
    """Draw the static map, the robot's trajectory robot[T, 3] (m, rad), humans[T, N, 3] tracks
    and their last positions as disks, and the goal; save to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    occ = np.asarray(occupancy)
    H, W = occ.shape
    fig, ax = plt.subplots(figsize=(6, 6 * H / W))
    ax.imshow(occ, origin="lower", cmap="Greys", extent=(-res / 2, (W - .5) * res, -res / 2, (H - .5) * res))
    if extra is not None:
        ax.imshow(np.ma.masked_equal(np.asarray(extra), 0), origin="lower", cmap="autumn", alpha=0.5,
                  extent=(-res / 2, (W - .5) * res, -res / 2, (H - .5) * res))
    robot = np.asarray(robot)
    ax.plot(robot[:, 0], robot[:, 1], "-", color="tab:blue", lw=1.5, label="robot")
    x, y, th = robot[-1]
    ax.add_patch(plt.Circle((x, y), robot_radius, color="tab:blue", alpha=0.6))
    ax.arrow(x, y, 0.4 * np.cos(th), 0.4 * np.sin(th), width=0.03, color="k")
    if humans is not None:
        humans = np.asarray(humans)
        valid = np.ones(humans.shape[1], bool) if human_valid is None else np.asarray(human_valid)
        for i in np.nonzero(valid)[0]:
            ax.plot(humans[:, i, 0], humans[:, i, 1], ":", color="tab:red", lw=1)
            ax.add_patch(plt.Circle(tuple(humans[-1, i, :2]), human_radius, color="tab:red", alpha=0.6))
    if goal is not None:
        ax.plot(goal[0], goal[1], "*", color="tab:green", ms=14, label="goal")
    ax.set_xlim(0, W * res)
    ax.set_ylim(0, H * res)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
