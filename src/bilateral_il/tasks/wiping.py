"""Judging a wipe from the eraser's trace (spec §8.2): erased-cell coverage in each of the three directions, and
the force.

The board carries "ink" as 1 mm cells over each direction's commanded passes. A cell is erased when it lies under
the eraser's face while the eraser presses with more than ERASE_FORCE_N, and the eraser has slid over it for more
than ERASE_SLIDE_M in total.
"""

from __future__ import annotations

import numpy as np

from .ink import runs_of

CELL_M = 0.001
ERASE_FORCE_N = 0.2
ERASE_SLIDE_M = 0.010
FACE_HALF_M = (0.010, 0.012)  # the eraser's face, (u, v) half sizes: 20 x 24 mm
COVERAGE_MIN = 0.9
CONTACT_MIN = 0.95
LIFT_MIN_S = 0.5  # the eraser lifts only between directions; a shorter loss of contact is a failure to hold it
MEAN_FORCE_RANGE_N = (0.5, 3.0)
STEP_M = 0.0005  # the trace is walked in 0.5 mm steps


def _cells_under(points: np.ndarray, origin: np.ndarray, shape: tuple[int, int]) -> list[np.ndarray]:
    out = []
    hu, hv = int(round(FACE_HALF_M[0] / CELL_M)), int(round(FACE_HALF_M[1] / CELL_M))
    for p in points:
        i, j = np.round((p - origin) / CELL_M).astype(int)
        out.append((slice(max(i - hu, 0), min(i + hu + 1, shape[0])), slice(max(j - hv, 0), min(j + hv + 1, shape[1]))))
    return out


def contact_spans(pressing: np.ndarray) -> list[list[int]]:
    """[start, stop) tick spans of pressing, joined across gaps shorter than a deliberate lift (LIFT_MIN_S): one
    span per direction wiped."""
    spans = []
    for a, b in runs_of(pressing):
        if spans and (a - spans[-1][1]) * 1e-3 < LIFT_MIN_S:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    return spans


def judge_wiping(uv: np.ndarray, normal_force_n: np.ndarray, direction_strokes: list[np.ndarray],
                 deciding_directions: int | None = None) -> dict:
    """uv (T, 2) eraser centre on the board [m]; direction_strokes: each direction's commanded path (N, 2), in
    wiping order. `deciding_directions`: only the first so many decide (the paper's task is one wipe of three
    directions, where a file holds two): the trace is judged up to the end of its contact span of that number,
    the spans dealt out to the directions in time order as a writing judge deals pen-down segments to strokes (the
    whole trace when it has fewer spans)."""
    normal_force_n = np.asarray(normal_force_n) if len(normal_force_n) else np.zeros(1)
    uv = uv if len(uv) else np.zeros((1, 2))
    stop = None
    if deciding_directions is not None:
        if not 1 <= deciding_directions <= len(direction_strokes):
            raise ValueError(f"deciding_directions {deciding_directions}: expected 1 to the "
                             f"{len(direction_strokes)} directions of the run")
        spans = contact_spans(normal_force_n > ERASE_FORCE_N)
        stop = spans[deciding_directions - 1][1] if len(spans) >= deciding_directions else None
        direction_strokes = direction_strokes[:deciding_directions]
        if stop is not None:
            normal_force_n, uv = normal_force_n[:stop], uv[:stop]
    pts = np.concatenate(direction_strokes)
    origin = pts.min(0) - 0.03
    shape = tuple(np.ceil((pts.max(0) + 0.03 - origin) / CELL_M).astype(int) + 1)
    slide = np.zeros(shape)
    pressing = normal_force_n > ERASE_FORCE_N
    last = None
    for k in np.flatnonzero(pressing):
        p = uv[k]
        if last is None or not pressing[k - 1]:
            last = p
            continue
        d = float(np.linalg.norm(p - last))
        if d >= STEP_M:
            for cells in _cells_under([(p + last) / 2], origin, shape):
                slide[cells] += d
            last = p
    erased = slide > ERASE_SLIDE_M
    directions = []
    for stroke in direction_strokes:
        target = np.zeros(shape, bool)
        dense = stroke if len(stroke) > 200 else np.concatenate(
            [np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / CELL_M))) for a, b in zip(stroke[:-1], stroke[1:])])
        for cells in _cells_under(dense, origin, shape):
            target[cells] = True
        directions.append(float(erased[target].mean()))
    mean_f = float(normal_force_n[pressing].mean()) if pressing.any() else 0.0
    in_contact = sum(b - a for a, b in runs_of(pressing))
    span_ticks = sum(b - a for a, b in contact_spans(pressing))
    contact = in_contact / span_ticks if span_ticks else 0.0
    reasons = [f"direction {i + 1}: {100 * c:.1f} % of its cells erased, need {100 * COVERAGE_MIN:.0f} %"
               for i, c in enumerate(directions) if c < COVERAGE_MIN]
    if not MEAN_FORCE_RANGE_N[0] <= mean_f <= MEAN_FORCE_RANGE_N[1]:
        reasons.append(f"mean force {mean_f:.2f} N outside {MEAN_FORCE_RANGE_N[0]}-{MEAN_FORCE_RANGE_N[1]} N")
    if contact < CONTACT_MIN:
        reasons.append(f"contact {100 * contact:.1f} % of wiping time, need {100 * CONTACT_MIN:.0f} %")
    return {"success": not reasons, "reasons": reasons, "coverage": directions, "mean_force_n": mean_f,
            "contact_ratio": contact, "deciding_stop_tick": stop}
