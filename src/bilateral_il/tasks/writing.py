"""Judging written letters from the follower's ink trace (spec-bilateral-sim §8.1).

Letters are judged in the order they were written: the pen-down segments are dealt out to the template letters in
time order, each letter taking as many segments as it has strokes, so a letter written five times is judged five
times. Shape is compared after the best translation and size of each letter (spec §8.1 point 4: "optionally scale
it too; scale error itself counts as a metric"), and the offset and the size are reported and bounded on their own.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..operator.font import path_length
from .ink import contact_runs
from .shape import best_fit, frechet, gate, resample

JUDGE_VERSION = 2
"""Written into every evaluation, so that one judged by another version is judged again from its saved traces.
1 (to session 37): shape after the best translation alone, strokes against the template's lengths, letters' places
compared at size 1. 2: shape after the best translation and size (bounded by SIZE_RANGE), strokes against the
template's at the letter's size and short strokes up to STROKE_EXTRA_MM longer, places against the text's layout
at its own spacing."""
HAUSDORFF_MAX_MM = 3.5
"""Shape tolerance after the best translation and size, set by what the demonstrations themselves reach (spec §12
point 6): the letters of 132 randomised demonstration files (30 of B, 93 of ABC, 9 of XYZ; all but 3 ABC's pass,
those with a stroke cut to 10 %) are at most 2.96 mm from the nominal template, while a missing bump of a 30 mm B
moves the ink at least 7 mm from it. Judged after the translation alone and with judge version 1's lengths and
places, 6 of the 30 B's, 60 of the 93 ABC's and 4 of the 9 XYZ's failed; the B's by their size, up to 4.39 mm."""
SIZE_RANGE = (0.8, 1.4)
"""The letter's size against the template's. The operator's own letters vary by ±10 % (spec §7.3), and the
follower's ink is 3-12 % larger than the leader's path in the 4ch teleoperation (docs/closed-loop.md): the passing
letters of the same demonstrations are 0.94-1.28x. Far outside it a letter is a scribble fitted at any size."""
STROKE_LENGTH_SHORT = 0.2
STROKE_LENGTH_LONG = 0.4
STROKE_EXTRA_MM = 12.0
"""Each pen-down segment's ink length between 20 % shorter and 40 % longer than its template stroke at the
letter's size (spec §8.1 point 3 asks ±20 %), or for strokes so short that those shares are finer, at most
HAUSDORFF_MAX_MM shorter and STROKE_EXTRA_MM longer. Shorter means part of the stroke is missing. Longer is allowed
more, because this rig's pen skids at both ends of a stroke as it lands and lifts (the 4ch position loop is a
joint-space stiffness, spec §12 point 6): B's strokes reach 133 %, and the 111 bars of A (12 mm) in 93 randomised
ABC demonstration files are a median 3.6 mm and at most 9.8 mm longer (judge version 1 allowed 4.8 mm there).
The Hausdorff bound keeps the extra ink on the letter; a stroke broken in two, or a missing bump, still fails
(segments, Hausdorff)."""
LENGTH_GATE_M = 0.001
"""Ink length is measured over points at least 1 mm apart, so that the pen's sub-millimetre jitter while it presses
at a stroke's ends does not count as length."""
SAMPLE_STEP_M = 0.0005


@dataclass
class LetterJudgement:
    letter: str
    index: int
    segments: int
    expected_segments: int
    length_ratios: list[float] = field(default_factory=list)
    """Each segment's ink length against its template stroke's at the letter's size."""
    size: float = float("nan")
    """The letter's size against the template's (best_fit)."""
    hausdorff_mm: float = float("nan")
    frechet_mm: float = float("nan")
    offset_mm: tuple[float, float] = (float("nan"), float("nan"))
    """How far the best fit moves the ink's centroid to lay it onto the template (u, v) [mm]."""
    centroid_mm: tuple[float, float] = (float("nan"), float("nan"))
    """The ink's centroid on the paper (u, v) [mm]."""
    success: bool = False
    reasons: list[str] = field(default_factory=list)
    stop_tick: int | None = None
    """Where its last pen-down segment ends (exclusive), None without one."""

    def to_dict(self) -> dict:
        """JSON-ready: NaN (a figure that could not be computed) becomes None."""
        clean = lambda v: None if isinstance(v, float) and v != v else v  # noqa: E731
        return {k: (tuple(clean(x) for x in v) if isinstance(v, tuple) else clean(v)) for k, v in asdict(self).items()}


def judge_letters(ink_uvw: np.ndarray, normal_force_n: np.ndarray, letters: list[tuple[str, list[np.ndarray]]],
                  dt_s: float = 1e-3, extra_allowed: bool = False) -> list[LetterJudgement]:
    """ink_uvw (T, 3): the follower's tip in surface coordinates (u, v on the paper, w off it) [m] (or (T, 2));
    letters: (character, template strokes in m) in writing order. Pen-down segments after the last letter fail it,
    unless `extra_allowed` (what is written after the judged task)."""
    runs = contact_runs(normal_force_n, dt_s, ink_uvw)
    ink_uv = ink_uvw[:, :2]
    out, next_run = [], 0
    for index, (char, strokes) in enumerate(letters):
        mine = runs[next_run:next_run + len(strokes)]
        next_run += len(strokes)
        j = LetterJudgement(char, index, len(mine), len(strokes), stop_tick=mine[-1][1] if mine else None)
        if len(mine) != len(strokes):
            j.reasons.append(f"{len(mine)} pen-down segments where the letter has {len(strokes)} strokes")
        if mine:
            pieces = [resample(ink_uv[a:b], SAMPLE_STEP_M) for a, b in mine]
            template = np.concatenate([resample(s, SAMPLE_STEP_M) for s in strokes])
            fit = best_fit(np.concatenate(pieces), template)
            j.offset_mm = tuple(float(x) for x in -fit.offset * 1000)
            j.centroid_mm = tuple(float(x) for x in fit.centroid * 1000)
            j.size = fit.size
            j.hausdorff_mm = 1000 * fit.distance
            fitted = [fit.apply(p) for p in pieces]
            for k, (piece, stroke) in enumerate(zip(fitted, strokes)):
                ink_m, template_m = path_length(gate(piece, LENGTH_GATE_M)), path_length(stroke)
                ratio = ink_m / template_m
                j.length_ratios.append(round(ratio, 3))
                short_m = max(STROKE_LENGTH_SHORT * template_m, HAUSDORFF_MAX_MM / 1000)
                long_m = max(STROKE_LENGTH_LONG * template_m, STROKE_EXTRA_MM / 1000)
                if not -short_m <= ink_m - template_m <= long_m:
                    j.reasons.append(f"stroke {k + 1}: ink length {100 * ratio:.0f} % of the template's")
            if len(mine) == len(strokes):
                j.frechet_mm = 1000 * max(frechet(resample(p, 0.001), resample(s, 0.001)) for p, s in zip(fitted, strokes))
            if not SIZE_RANGE[0] <= j.size <= SIZE_RANGE[1]:
                j.reasons.append(f"drawn at {j.size:.2f}x the template's size, outside "
                                 f"{SIZE_RANGE[0]}-{SIZE_RANGE[1]}x")
            if j.hausdorff_mm > HAUSDORFF_MAX_MM:
                j.reasons.append(f"Hausdorff {j.hausdorff_mm:.2f} mm after translation and size > "
                                 f"{HAUSDORFF_MAX_MM} mm")
        j.success = not j.reasons
        out.append(j)
    if next_run < len(runs) and not extra_allowed:
        out[-1].reasons.append(f"{len(runs) - next_run} extra pen-down segments after the last letter")
        out[-1].success = False
    return out


PLACE_TOLERANCE_MM = 5.0
"""Letters keep their places: any two letters' inks lie from each other as their templates do at the text's size
(place_error_mm), within this much. Each letter is fitted on its own, so without this a text written as letters
piled on one spot would pass. The operator writes the whole text larger or smaller (spec §7.3), places too, so the
layout is compared at its own spacing (bounded by SIZE_RANGE): in the randomised ABC and XYZ demonstration files
that pass (99 of 102) any two letters lie within 2.9 mm of it from each other (median 1.5 mm), at 0.88-1.09x
spacing. Compared at size 1, as judge version 1 did, 14 of the 102 were out of place."""
MEAN_FORCE_RANGE_N = (0.2, 1.5)
"""Mean pen force while in contact (spec §8.1 point 2): enough to leave ink, below what tears paper."""
MAX_FORCE_N = 3.0
"""The Touch's peak force (spec §5.2): more is a crash into the paper, not writing."""


def place_error_mm(letters: list[LetterJudgement], templates: list[list[np.ndarray]]) -> tuple[float, float]:
    """How the letters lie against each other: (spacing, error). spacing: the least-squares scale of the text's
    layout, the letters' ink centroids against the template points their fits lay them on (1 where the templates
    share one place, as a letter written again over itself, or fewer than two are written); error: the most that two
    letters' centroids lie from each other otherwise than that layout puts them [mm] (at spacing 1, how much their
    fits' offsets differ). `templates`: each letter's template strokes [m]."""
    placed = [(j, t) for j, t in zip(letters, templates) if j.segments]
    if len(placed) < 2:
        return 1.0, 0.0
    ink = np.array([j.centroid_mm for j, _ in placed])
    on_template = ink - np.array([j.offset_mm for j, _ in placed])  # where the fit lays each ink's centroid
    ink, on_template = ink - ink.mean(0), on_template - on_template.mean(0)
    centres = 1000 * np.array([np.concatenate(t).mean(0) for _, t in placed])
    one_place = np.ptp(centres, axis=0).max() < 1.0
    spacing = 1.0 if one_place else float(np.sum(ink * on_template) / np.sum(on_template ** 2))
    off = ink - spacing * on_template
    return spacing, float(np.linalg.norm(off[:, None] - off[None], axis=2).max())


def judge_writing(ink_uvw: np.ndarray, normal_force_n: np.ndarray, letters: list[tuple[str, list[np.ndarray]]],
                  dt_s: float = 1e-3, deciding_letters: int | None = None) -> dict:
    """The whole verdict on a writing run: every letter (in order) and the force. `deciding_letters`: only the first
    so many letters decide success and count in letters_ok (the paper's ABC task is one ABC, where the templates
    are a file's three); the others are judged too, in `letters`. The force is judged up to the end of the deciding
    letters' last pen-down segment (the whole run without deciding letters, or when none was written): what a
    trial writes after its task does not decide it, nor do pen-down segments after the last letter then."""
    from .ink import INK_FORCE_N  # noqa: PLC0415

    if deciding_letters is not None and not 1 <= deciding_letters <= len(letters):
        raise ValueError(f"deciding_letters {deciding_letters}: expected 1 to the {len(letters)} letters of the run")
    every = judge_letters(ink_uvw, normal_force_n, letters, dt_s, extra_allowed=deciding_letters is not None)
    deciding = every[:deciding_letters]
    stop = max((j.stop_tick for j in deciding if j.stop_tick is not None), default=None)
    if deciding_letters is not None and stop is not None:
        normal_force_n = normal_force_n[:stop]
    normal_force_n = np.asarray(normal_force_n) if len(normal_force_n) else np.zeros(1)
    down = normal_force_n > INK_FORCE_N
    mean_f = float(normal_force_n[down].mean()) if down.any() else 0.0
    reasons = [f"letter {j.index + 1} ({j.letter}): {r}" for j in deciding for r in j.reasons]
    if not MEAN_FORCE_RANGE_N[0] <= mean_f <= MEAN_FORCE_RANGE_N[1]:
        reasons.append(f"mean force {mean_f:.2f} N outside {MEAN_FORCE_RANGE_N[0]}-{MEAN_FORCE_RANGE_N[1]} N")
    spacing, place_mm = place_error_mm(deciding, [strokes for _, strokes in letters[:len(deciding)]])
    if not SIZE_RANGE[0] <= spacing <= SIZE_RANGE[1]:
        reasons.append(f"letters out of place: spaced at {spacing:.2f}x the template's, outside "
                       f"{SIZE_RANGE[0]}-{SIZE_RANGE[1]}x")
    if place_mm > PLACE_TOLERANCE_MM:
        reasons.append(f"letters out of place: two lie {place_mm:.1f} mm off the text's layout from each other > "
                       f"{PLACE_TOLERANCE_MM} mm")
    if normal_force_n.max() >= MAX_FORCE_N:
        reasons.append(f"peak force {normal_force_n.max():.2f} N >= {MAX_FORCE_N} N")
    return {"success": not reasons, "reasons": reasons, "mean_force_n": mean_f,
            "max_force_n": float(normal_force_n.max()),
            "letters": [j.to_dict() | {"deciding": i < len(deciding)} for i, j in enumerate(every)],
            "letters_ok": sum(j.success for j in deciding), "letters_total": len(deciding),
            "deciding_stop_tick": stop}
