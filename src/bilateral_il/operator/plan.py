"""What the operator does, as a list of segments on a surface: approach, descend until contact is felt, press,
stroke, release, lift, transit (spec-bilateral-sim §7.3, §12 points 4 and 6).

Positions are (u, v, w) in a surface frame: u, v on the surface, w along its normal. The operator knows the
surface's orientation (it can see the tilt) but not its height: it finds it by touch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..sim.scene import PAPER_CENTER_XY_M
from . import font
from .font import path_length
from .style import OperatorStyle

# phase codes, logged with every tick as the operator's phase label
PHASES = {"hold": 0, "approach": 1, "descend": 2, "press": 3, "stroke": 4, "release": 5, "lift": 6, "transit": 7}
PHASE_NAMES = {v: k for k, v in PHASES.items()}


@dataclass(frozen=True)
class SurfaceFrame:
    """origin + u·t1 + v·t2 + w·normal, in the follower's base frame [m]."""

    origin: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    normal: np.ndarray

    @property
    def basis(self) -> np.ndarray:
        """Rows t1, t2, normal: world = origin + uvw @ basis."""
        return np.stack([self.t1, self.t2, self.normal])

    def to_world(self, uvw: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(uvw) @ self.basis

    def to_surface(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p) - self.origin) @ self.basis.T


def paper_frame(center_xy_m=PAPER_CENTER_XY_M) -> SurfaceFrame:
    """Horizontal paper: letters' right is world −y and their up is world +x; w is the height above the table."""
    return SurfaceFrame(np.array([center_xy_m[0], center_xy_m[1], 0.0]), np.array([0.0, -1.0, 0.0]),
                        np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))


def board_frame(center_m: np.ndarray, tilt_deg: float) -> SurfaceFrame:
    """A board tilted about world y, its far (+x) side raised by tilt_deg; u along world −y, v up the slope."""
    a = np.deg2rad(tilt_deg)
    return SurfaceFrame(np.asarray(center_m, float), np.array([0.0, -1.0, 0.0]), np.array([np.cos(a), 0.0, np.sin(a)]),
                        np.array([-np.sin(a), 0.0, np.cos(a)]))


@dataclass(frozen=True)
class OperatorConfig:
    """The scripted hand: impedance at the leader's stylus tip (spec §7.1) and the timing of its moves."""

    k_tangential_n_per_m: float = 300.0
    b_tangential_ns_per_m: float = 8.0
    k_normal_n_per_m: float = 60.0
    b_normal_ns_per_m: float = 3.0
    press_force_n: float = 0.6
    """Press force feed-forward during strokes [N] (spec §7.1: 0.5-1.0 N)."""
    overshoot_m: float = 0.001
    """The reference sits this far beyond the felt surface while pressing [m] (spec §7.1: up to 3 mm)."""
    hover_w_m: float = 0.09
    """Start height along the normal [m]: the same whatever the surface, so a model cannot know it at t = 0."""
    descend_speed_m_s: float = 0.025
    """Constant approach speed until contact is felt [m/s] (spec §12 point 4)."""
    first_descend_speed_m_s: float | None = None
    """Deviation (option): the first descent's speed, from the hover pose to the first touch [m/s] (None:
    descend_speed_m_s). A model predicting 0.4 s ahead cannot know where the paper is until it touches, so it
    extrapolates the descent into the paper by up to this speed times 0.4 s."""
    contact_felt_n: float = 0.2
    """Resistance along the normal that the hand takes for contact [N]."""
    max_descend_s: float = 6.0
    press_s: float = 0.4
    """Press-force ramp up [s] (spec §7.1: 0.4 s)."""
    release_s: float = 0.6
    """Press-force ramp down before a lift, against skid (spec §12 point 6) [s]."""
    lift_m: float = 0.008
    """Pen-up height between strokes [m]."""
    lift_s: float = 0.3
    stroke_speed_m_s: float = 0.035
    """Mean tangential speed along a stroke piece [m/s] (spec §7.3: 1-3 cm/s)."""
    transit_speed_m_s: float = 0.05
    min_move_s: float = 0.25
    corner_deg: float = 60.0
    """A stroke stops at turns sharper than this, as a hand does, and restarts with a min-jerk profile."""
    settle_s: float = 0.3
    rest_s: float = 0.5


@dataclass(frozen=True)
class Segment:
    kind: str
    """One of PHASES."""
    duration_s: float
    pieces: list[np.ndarray] = field(default_factory=list)
    """stroke: polylines (N, 2) in (u, v) [m], each timed min-jerk; move kinds: one target (1, 2) or none."""
    w: float | None = None
    """Target normal coordinate: absolute [m] for approach/hold; an offset from the felt surface for lift/transit."""
    press_n: float = 0.0
    stroke: int = -1
    """Index of the template stroke this segment draws, −1 when none."""
    speed_m_s: float | None = None
    """descend: its constant speed [m/s] (None: OperatorConfig.descend_speed_m_s)."""


def split_at_corners(path: np.ndarray, corner_deg: float) -> list[np.ndarray]:
    """Cut a polyline where it turns by more than corner_deg."""
    d = np.diff(path, axis=0)
    keep = np.linalg.norm(d, axis=1) > 1e-9
    path = np.concatenate([path[:1], path[1:][keep]])
    d = np.diff(path, axis=0)
    if len(d) < 2:
        return [path]
    h = d / np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.degrees(np.arccos(np.clip((h[:-1] * h[1:]).sum(1), -1.0, 1.0)))
    cuts = [0] + [i + 1 for i in np.flatnonzero(turn > corner_deg)] + [len(path) - 1]
    return [path[a:b + 1] for a, b in zip(cuts[:-1], cuts[1:])]


def _pen_down(cfg: OperatorConfig, style: OperatorStyle, stroke: np.ndarray, index: int, press: float,
              pieces: list[np.ndarray] | None = None) -> list[Segment]:
    """descend → press → stroke → release → lift, starting above the stroke's first point."""
    pieces = pieces if pieces is not None else split_at_corners(stroke, cfg.corner_deg)
    speed = cfg.stroke_speed_m_s * style.speed_scale
    duration = sum(max(cfg.min_move_s, path_length(p) / speed) for p in pieces)
    descent = cfg.first_descend_speed_m_s if index == 0 and cfg.first_descend_speed_m_s else cfg.descend_speed_m_s
    return [Segment("descend", cfg.max_descend_s * cfg.descend_speed_m_s / descent, speed_m_s=descent),
            Segment("press", cfg.press_s, press_n=press),
            Segment("stroke", duration, pieces=pieces, press_n=press, stroke=index),
            Segment("release", cfg.release_s),
            Segment("lift", cfg.lift_s, w=cfg.lift_m)]


def _transit(cfg: OperatorConfig, style: OperatorStyle, start: np.ndarray, target: np.ndarray) -> Segment:
    d = float(np.linalg.norm(target - start))
    return Segment("transit", max(cfg.min_move_s, d / (cfg.transit_speed_m_s * style.speed_scale)),
                   pieces=[target[None]], w=cfg.lift_m)


def stroke_plan(strokes: list[np.ndarray], cfg: OperatorConfig, style: OperatorStyle,
                pieces: list[list[np.ndarray]] | None = None) -> list[Segment]:
    """Hold above the first stroke at hover height, then each stroke pen-down, with lifts and transits between."""
    press = cfg.press_force_n if style.press_force_n is None else style.press_force_n
    plan = [Segment("hold", cfg.settle_s, w=cfg.hover_w_m)]
    for i, stroke in enumerate(strokes):
        if i:
            plan.append(_transit(cfg, style, strokes[i - 1][-1], stroke[0]))
        plan += _pen_down(cfg, style, stroke, i, press, None if pieces is None else pieces[i])
    plan.append(Segment("hold", cfg.rest_s))
    return plan


def writing_letters(text: str, repetitions: int, style: OperatorStyle) -> list[tuple[str, list[np.ndarray]]]:
    """(letter, template strokes in (u, v) [m]) in writing order, the text written `repetitions` times in place."""
    if repetitions < 1:
        raise ValueError(f"repetitions must be >= 1, got {repetitions}")
    text = font.check_text(text)
    offset = np.asarray(style.start_offset_m)
    one = [(c, [s + offset for s in strokes]) for c, strokes in zip(text, font.layout(text, style.letter_scale))]
    return one * repetitions


WIPE_DIRECTIONS_DEG = (0.0, 90.0, 45.0)  # across the board, up the slope, diagonal: three directions
WIPE_HALF_LENGTH_M = 0.02
WIPE_ROUND_TRIPS = 3


def wiping_strokes(repetitions: int, style: OperatorStyle) -> tuple[list[np.ndarray], list[list[np.ndarray]]]:
    """Per direction, one pen-down stroke of back-and-forth passes (each pass its own min-jerk piece)."""
    if repetitions < 1:
        raise ValueError(f"repetitions must be >= 1, got {repetitions}")
    offset = np.asarray(style.start_offset_m)
    strokes, pieces = [], []
    for _ in range(repetitions):
        for angle in WIPE_DIRECTIONS_DEG:
            a = np.deg2rad(angle)
            h = WIPE_HALF_LENGTH_M * style.letter_scale * np.array([np.cos(a), np.sin(a)])
            ends = [offset - h] + [offset + h, offset - h] * WIPE_ROUND_TRIPS
            passes = [np.stack([p, q]) for p, q in zip(ends[:-1], ends[1:])]
            strokes.append(np.concatenate([passes[0], *(p[1:] for p in passes[1:])]))
            pieces.append(passes)
    return strokes, pieces
