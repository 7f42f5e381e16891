"""Figures people would rather look at than read: ink traces over their targets."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..tasks import INK_FORCE_N  # noqa: E402
from ..io import atomic_path  # noqa: E402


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
    ax.set_title(title, fontsize=10)
    ax.plot([], [], color="tab:red", lw=6, alpha=0.25, label="target")
    ax.plot([], [], color="k", lw=1.2, label="follower ink")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
