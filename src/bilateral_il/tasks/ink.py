"""The follower's ink: where and when the pen touched the surface, split into pen-down segments."""

from __future__ import annotations

import numpy as np

INK_FORCE_N = 0.05
"""A tick deposits ink when the pen's normal force exceeds this (spec §6.5: F_ink = 0.05 N)."""
# Bounces: a contact run shorter than BOUNCE_MAX_S within BOUNCE_GAP_S of a longer one belongs to it (touch-down:
# the stroke that follows; lift-off: the stroke just ended). A 50 Hz command makes the pen bounce for about 40 ms
# at each touch-down (spec §12 point 15), and a lifting pen can tap the paper once more; a judge that counted these
# as strokes would fail every replay of a good demonstration.
BOUNCE_MAX_S = 0.06
BOUNCE_GAP_S = 0.1
LIFT_TAP_MAX_S = 0.1  # a pen lifted under a 50 Hz command taps the paper for up to five command steps
# A sliding pen loses contact for single ticks now and then (stick-slip against μ = 0.3; about 1 % of stroke ticks
# in the demonstrations). A gap this short moves the tip under 0.2 mm at 3 cm/s, less than a ballpoint's 0.5 mm
# line: it leaves no visible break, so it does not split a stroke.
INVISIBLE_GAP_S = 0.005
# Likewise a gap during which the pen stayed within a ballpoint's line width of where it lifted.
INVISIBLE_GAP_M = 0.0005


def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """The [start, stop) ranges where a boolean series is true."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2])]


def contact_runs(normal_force_n: np.ndarray, dt_s: float = 1e-3, positions: np.ndarray | None = None
                 ) -> list[tuple[int, int]]:
    """Pen-down segments as [start, stop) tick ranges: invisible gaps closed, touch-down bounces merged into the
    stroke that follows."""
    runs: list[tuple[int, int]] = []
    for a, b in runs_of(np.asarray(normal_force_n) > INK_FORCE_N):
        # the pen never left a line width of where it lifted (not: came back to the same point, as B's bumps do)
        unmoved = positions is not None and runs and \
            np.linalg.norm(positions[runs[-1][1]:a + 1] - positions[runs[-1][1] - 1], axis=1).max() < INVISIBLE_GAP_M
        if runs and ((a - runs[-1][1]) * dt_s < INVISIBLE_GAP_S or unmoved):
            runs[-1] = (runs[-1][0], b)
        else:
            runs.append((a, b))
    merged: list[tuple[int, int]] = []
    i = 0
    while i < len(runs):
        start, stop = runs[i]
        # touch-down bounce: a short run closely followed by contact joins the stroke that follows
        while i + 1 < len(runs) and (stop - start) * dt_s < BOUNCE_MAX_S and (runs[i + 1][0] - stop) * dt_s < BOUNCE_GAP_S:
            i += 1
            stop = runs[i][1]
        # lift-off bounce: a short run just after a stroke ends joins that stroke
        if merged and (stop - start) * dt_s <= LIFT_TAP_MAX_S and (start - merged[-1][1]) * dt_s < BOUNCE_GAP_S:
            merged[-1] = (merged[-1][0], stop)
        else:
            merged.append((start, stop))
        i += 1
    return merged
