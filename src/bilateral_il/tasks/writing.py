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
1 (to session 37): shape after the best translation alone, strokes against the template's lengths. 2: after the
best translation and size, strokes against the template's at the letter's size, the size bounded by SIZE_RANGE."""
HAUSDORFF_MAX_MM = 3.5
"""Shape tolerance after the best translation and size, set by what the demonstrations themselves reach (spec §12
point 6): the 18 demonstrations of two standard write-b runs score up to 2.96 mm against the nominal template,
while a missing bump of a 30 mm B moves the ink at least 7 mm from it. (Judged after the translation alone, as
judge version 1 did, the same demonstrations reach 4.39 mm, and 5 of the 18 fail: by their size.)"""
SIZE_RANGE = (0.8, 1.3)
"""The letter's size against the template's. The operator's own letters vary by ±10 % (spec §7.3), and the
follower's ink is 3-12 % larger than the leader's path in the 4ch teleoperation (docs/closed-loop.md): the same 18
demonstrations are 0.98-1.22x. Outside it a letter is a different letter, not the same one written larger."""
STROKE_LENGTH_SHORT = 0.2
STROKE_LENGTH_LONG = 0.4
"""Each pen-down segment's ink length between 20 % shorter and 40 % longer than its template stroke at the
letter's size (spec §8.1 point 3 asks ±20 %), or within HAUSDORFF_MAX_MM of it for strokes so short that those
shares are finer (a 12 mm bar). Shorter means part of the stroke is missing. Longer is allowed more, because this
rig's pen skids 2-4 mm at each stroke end as it lifts (the 4ch position loop is a joint-space stiffness, spec §12
point 6): randomised demonstrations reach 133 %. A stroke broken in two, or a missing bump, still fails (segments,
Hausdorff)."""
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
    success: bool = False
    reasons: list[str] = field(default_factory=list)
    stop_tick: int | None = None
    """Where its last pen-down segment ends (exclusive), None without one."""

    def to_dict(self) -> dict:
        """JSON-ready: NaN (a figure that could not be computed) becomes None."""
        clean = lambda v: None if isinstance(v, float) and v != v else v  # noqa: E731
        return {k: (tuple(clean(x) for x in v) if isinstance(v, tuple) else clean(v)) for k, v in asdict(self).items()}


def judge_letters(ink_uvw: np.ndarray, normal_force_n: np.ndarray, letters: list[tuple[str, list[np.ndarray]]],
                  dt_s: float = 1e-3) -> list[LetterJudgement]:
    """ink_uvw (T, 3): the follower's tip in surface coordinates (u, v on the paper, w off it) [m] (or (T, 2));
    letters: (character, template strokes in m) in writing order."""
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
            j.size = fit.size
            j.hausdorff_mm = 1000 * fit.distance
            shifted = [fit.apply(p) for p in pieces]
            for k, (piece, stroke) in enumerate(zip(shifted, strokes)):
                ink_m, template_m = path_length(gate(piece, LENGTH_GATE_M)), path_length(stroke)
                ratio = ink_m / template_m
                j.length_ratios.append(round(ratio, 3))
                short_m = max(STROKE_LENGTH_SHORT * template_m, HAUSDORFF_MAX_MM / 1000)
                long_m = max(STROKE_LENGTH_LONG * template_m, HAUSDORFF_MAX_MM / 1000)
                if not -short_m <= ink_m - template_m <= long_m:
                    j.reasons.append(f"stroke {k + 1}: ink length {100 * ratio:.0f} % of the template's")
            if len(mine) == len(strokes):
                j.frechet_mm = 1000 * max(frechet(resample(p, 0.001), resample(s, 0.001)) for p, s in zip(shifted, strokes))
            if not SIZE_RANGE[0] <= j.size <= SIZE_RANGE[1]:
                j.reasons.append(f"drawn at {j.size:.2f}x the template's size, outside {SIZE_RANGE[0]}-{SIZE_RANGE[1]}x")
            if j.hausdorff_mm > HAUSDORFF_MAX_MM:
                j.reasons.append(f"Hausdorff {j.hausdorff_mm:.2f} mm after translation and size > {HAUSDORFF_MAX_MM} mm")
        j.success = not j.reasons
        out.append(j)
    if next_run < len(runs):
        out[-1].reasons.append(f"{len(runs) - next_run} extra pen-down segments after the last letter")
        out[-1].success = False
    return out


PLACE_TOLERANCE_MM = 5.0
"""Letters keep their places: the best translations of the letters of one run differ by at most this much. Each
letter is aligned on its own, so without this a text written as letters piled on one spot would pass; the
demonstrations' letters agree to about 1 mm."""
MEAN_FORCE_RANGE_N = (0.2, 1.5)
"""Mean pen force while in contact (spec §8.1 point 2): enough to leave ink, below what tears paper."""
MAX_FORCE_N = 3.0
"""The Touch's peak force (spec §5.2): more is a crash into the paper, not writing."""


def judge_writing(ink_uvw: np.ndarray, normal_force_n: np.ndarray, letters: list[tuple[str, list[np.ndarray]]],
                  dt_s: float = 1e-3, deciding_letters: int | None = None) -> dict:
    """The whole verdict on a writing run: every letter (in order) and the force. `deciding_letters`: only the first
    so many letters decide success and count in letters_ok (the paper's ABC task is one ABC, where the templates
    are a file's three); the others are judged too, in `letters`. The force is judged up to the end of the deciding
    letters' last pen-down segment (the whole run without deciding letters, or when none was written): what a
    trial writes after its task does not decide it."""
    from .ink import INK_FORCE_N  # noqa: PLC0415

    if deciding_letters is not None and not 1 <= deciding_letters <= len(letters):
        raise ValueError(f"deciding_letters {deciding_letters}: expected 1 to the {len(letters)} letters of the run")
    every = judge_letters(ink_uvw, normal_force_n, letters, dt_s)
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
    offsets = np.array([j.offset_mm for j in deciding if j.segments], float)
    if len(offsets) > 1:
        spread = float(np.max(np.linalg.norm(offsets[:, None] - offsets[None], axis=2)))
        if spread > PLACE_TOLERANCE_MM:
            reasons.append(f"letters out of place: their offsets differ by {spread:.1f} mm > {PLACE_TOLERANCE_MM} mm")
    if normal_force_n.max() >= MAX_FORCE_N:
        reasons.append(f"peak force {normal_force_n.max():.2f} N >= {MAX_FORCE_N} N")
    return {"success": not reasons, "reasons": reasons, "mean_force_n": mean_f,
            "max_force_n": float(normal_force_n.max()),
            "letters": [j.to_dict() | {"deciding": i < len(deciding)} for i, j in enumerate(every)],
            "letters_ok": sum(j.success for j in deciding), "letters_total": len(deciding),
            "deciding_stop_tick": stop}
