"""The rig demo: the scripted operator writes or wipes under 4ch bilateral control; figures of how well the
follower tracked, a judgement of its ink, and a PNG of the ink over the target."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..control import Gains
from ..io import write_json
from ..operator import OperatorStyle, Task, demonstrate
from ..operator.plan import WIPE_DIRECTIONS_DEG, WIPE_HALF_LENGTH_M, writing_letters
from ..tasks import INK_FORCE_N, judge_letters
from .plots import ink_figure

STROKE_PHASE = 4


def pass_lengths(x: np.ndarray, hysteresis_m: float = 0.005) -> np.ndarray:
    """Travel of each pass of a back-and-forth motion x(t) [m]: turning points are extremes that the motion then
    leaves by more than the hysteresis (a zigzag filter, so sensor noise and stick-slip do not count as turns)."""
    turns, extreme, direction = [0], 0, 0.0
    for i in range(1, len(x)):
        if direction == 0.0:
            if abs(x[i] - x[0]) > hysteresis_m:
                direction, extreme = np.sign(x[i] - x[0]), i
        elif (x[i] - x[extreme]) * direction > 0:
            extreme = i
        elif (x[extreme] - x[i]) * direction > hysteresis_m:
            turns.append(extreme)
            direction, extreme = -direction, i
    turns.append(extreme)
    return np.abs(np.diff(x[turns]))


def tracking_figures(arrays: dict, task: Task, style: OperatorStyle) -> dict:
    """How the demonstration went: 4ch tracking, contact, force, and the judge of the ink."""
    leader, follower, fn, phase = arrays["leader"], arrays["follower"], arrays["normal_force_n"], arrays["phase"]
    stroke = phase == STROKE_PHASE
    rms = lambda x: np.sqrt(np.mean(np.square(x), axis=0)).tolist()  # noqa: E731
    figures = {
        "duration_s": float(arrays["time_s"][-1] + 1e-3),
        "rms_angle_error_rad": rms(leader[:, 0::3] - follower[:, 0::3]),
        "rms_torque_sum_nm": rms(leader[:, 2::3] + follower[:, 2::3]),
        "contact_ratio_in_strokes": float(np.mean(fn[stroke] > INK_FORCE_N)) if stroke.any() else 0.0,
        "mean_normal_force_in_strokes_n": float(fn[stroke].mean()) if stroke.any() else 0.0,
        "max_normal_force_n": float(fn.max()),
    }
    uvw = task.frame.to_surface(arrays["tip_pos_m"])
    if task.kind == "write":
        letters = writing_letters(task.text, task.repetitions, style)
        judged = judge_letters(uvw, fn, letters)
        figures["letters"] = [j.to_dict() for j in judged]
        figures["success"] = all(j.success for j in judged)
    else:
        directions = []
        for k in range(len(WIPE_DIRECTIONS_DEG) * task.repetitions):
            angle = np.deg2rad(WIPE_DIRECTIONS_DEG[k % len(WIPE_DIRECTIONS_DEG)])
            mask = stroke & (arrays["stroke"] == k)
            if not mask.any():  # the run ended (--duration-s) before this direction
                continue
            along = uvw[mask, :2] @ np.array([np.cos(angle), np.sin(angle)])
            passes = pass_lengths(along)
            commanded = 2 * WIPE_HALF_LENGTH_M * style.letter_scale
            directions.append({
                "direction_deg": float(np.rad2deg(angle)),
                "contact_ratio": float(np.mean(fn[mask] > INK_FORCE_N)),
                "mean_normal_force_n": float(fn[mask].mean()),
                "mean_pass_length_mm": float(1000 * passes.mean()),
                "commanded_pass_length_mm": float(1000 * commanded),
                "passes": int(len(passes)),
            })
        figures["directions"] = directions
    return figures


def run_rig_demo(task: Task, gains: Gains, out: Path, style: OperatorStyle = OperatorStyle(),
                 rng: np.random.Generator | None = None, max_seconds: float | None = None) -> dict:
    """Demonstrate, judge, and write out/ink.png and out/tracking.json; returns the figures."""
    t0 = time.perf_counter()
    arrays, _, strokes = demonstrate(task, gains, style, rng, max_seconds)
    wall = time.perf_counter() - t0
    figures = tracking_figures(arrays, task, style)
    figures.update(wall_s=wall, realtime_factor=figures["duration_s"] / wall, task=task.kind,
                   condition={"paper_height_mm": task.paper_height_mm} if task.kind == "write" else {"tilt_deg": task.tilt_deg},
                   text=task.text if task.kind == "write" else None, gains=vars(gains))
    uv = task.frame.to_surface(arrays["tip_pos_m"])[:, :2]
    if task.kind == "write":
        title = f"{task.text} at paper height {task.paper_height_mm:g} mm"
        if "letters" in figures:
            title += " - Hausdorff " + ", ".join("-" if j["hausdorff_mm"] is None else f"{j['hausdorff_mm']:.1f}"
                                                 for j in figures["letters"]) + " mm"
    else:
        title = f"wiping at tilt {task.tilt_deg:g} deg"
    ink_figure(out / "ink.png", uv, arrays["normal_force_n"], strokes, title)
    write_json(out / "tracking.json", figures)
    return figures
