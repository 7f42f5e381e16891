"""Figures people would rather look at than read: ink traces over their targets."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io import atomic_path  # noqa: E402
from ..tasks import INK_FORCE_N  # noqa: E402


def _wrapped(title: str) -> str:
    """A title that fits its figure: a recipe's method key runs to 150 characters."""
    return textwrap.fill(title, 80)


def ink_figure(path: Path, ink_uv: np.ndarray, normal_force_n: np.ndarray, strokes: list[np.ndarray], title: str) -> None:
    """The follower's ink (black, where the pen pressed) and its path in the air (grey) over the target strokes."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for s in strokes:
        ax.plot(1000 * s[:, 0], 1000 * s[:, 1], color="tab:red", lw=6, alpha=0.25, solid_capstyle="round")
    ax.plot(1000 * ink_uv[:, 0], 1000 * ink_uv[:, 1], color="0.75", lw=0.5)
    down = np.asarray(normal_force_n) > INK_FORCE_N
    ax.plot(np.where(down, 1000 * ink_uv[:, 0], np.nan), np.where(down, 1000 * ink_uv[:, 1], np.nan), color="k", lw=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("u [mm]")
    ax.set_ylabel("v [mm]")
    ax.set_title(_wrapped(title), fontsize=10)
    ax.plot([], [], color="tab:red", lw=6, alpha=0.25, label="target")
    ax.plot([], [], color="k", lw=1.2, label="follower ink")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def episode_figure(path: Path, episode, ink_uv: np.ndarray | None, strokes: list[np.ndarray] | None, title: str) -> None:
    """Leader and follower angle, velocity and torque per joint over time, and the ink trace when there is one."""
    from ..data import QUANTITIES, UNITS  # noqa: PLC0415

    n = episode.n_joints
    cols = n + (1 if ink_uv is not None else 0)
    fig, axes = plt.subplots(3, cols, figsize=(3.2 * cols, 6.5), squeeze=False)
    t = np.arange(episode.length) / episode.fps
    for j in range(n):
        for r, q in enumerate(QUANTITIES):
            ax = axes[r, j]
            ax.plot(t, episode.leader[:, 3 * j + r], lw=0.8, label="leader")
            ax.plot(t, episode.follower[:, 3 * j + r], lw=0.8, label="follower", alpha=0.8)
            ax.set_title(f"j{j + 1}.{q} [{UNITS[q]}]", fontsize=9)
            if r == 2:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    if ink_uv is not None:
        gs = axes[0, -1].get_gridspec()
        for r in range(3):
            axes[r, -1].remove()
        ax = fig.add_subplot(gs[:, -1])
        for s in strokes or []:
            ax.plot(1000 * s[:, 0], 1000 * s[:, 1], color="tab:red", lw=5, alpha=0.25)
        fn = episode.sim["normal_force"]
        down = fn > INK_FORCE_N
        ax.plot(np.where(down, 1000 * ink_uv[:, 0], np.nan), np.where(down, 1000 * ink_uv[:, 1], np.nan), "k", lw=1)
        ax.set_aspect("equal")
        ax.set_title("follower ink [mm]", fontsize=9)
    fig.suptitle(_wrapped(title), fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def pe_figure(path: Path, curves: dict[str, tuple[np.ndarray, np.ndarray]], title: str) -> None:
    """PE divergence over time per channel (the paper's Fig. 14-style plot)."""
    fig, axes = plt.subplots(len(curves), 1, figsize=(7, 2.2 * len(curves)), squeeze=False, sharex=True)
    for ax, (name, (t, s)) in zip(axes[:, 0], curves.items()):
        ax.plot(t, s, lw=1)
        ax.set_ylabel(f"PE {name}", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(_wrapped(title), fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
