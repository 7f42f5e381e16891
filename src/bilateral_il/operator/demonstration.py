"""A demonstration: the scripted operator writes or wipes on the leader while the 4ch law drives the follower."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import Gains
from ..sim import Rig, SceneConfig, inverse
from ..sim.recording import Recording
from ..sim.scene import BOARD_CENTER_M, BOARD_HALF_SIZE_M, PAPER_HALF_SIZE_M
from .hand import ScriptedOperator
from .plan import OperatorConfig, SurfaceFrame, board_frame, paper_frame, stroke_plan, wiping_strokes, writing_letters
from .style import OperatorStyle

WIPE_PRESS_N = 1.0  # spec §8.2 wants a mean normal force in 0.5-3 N
WIPE_OVERSHOOT_M = 0.002


@dataclass(frozen=True)
class Task:
    """A writing or wiping task at one condition."""

    kind: str
    """"write" or "wipe"."""
    text: str = "B"
    repetitions: int = 1
    paper_height_mm: float | None = None
    tilt_deg: float | None = None

    def __post_init__(self):
        if self.kind not in ("write", "wipe"):
            raise ValueError(f"task must be 'write' or 'wipe', got {self.kind!r}")

    @property
    def frame(self) -> SurfaceFrame:
        """The surface the operator works on: the paper, or the board at its tilt."""
        return paper_frame() if self.kind == "write" else board_frame(BOARD_CENTER_M, self.tilt_deg)

    @property
    def surface_half_size_m(self) -> float:
        return PAPER_HALF_SIZE_M if self.kind == "write" else BOARD_HALF_SIZE_M

    @property
    def scene(self) -> SceneConfig:
        if self.kind == "write":
            return SceneConfig(paper_height_mm=self.paper_height_mm)
        return SceneConfig(tilt_deg=self.tilt_deg)


def operator_config(task: Task, **overrides) -> OperatorConfig:
    """The hand's defaults for a task: pen writing as OperatorConfig, wiping with a firmer press on a board."""
    if task.kind == "wipe":
        overrides = dict(press_force_n=WIPE_PRESS_N, overshoot_m=WIPE_OVERSHOOT_M, hover_w_m=0.02,
                         stroke_speed_m_s=0.03) | overrides
    return OperatorConfig(**overrides)


def make_operator(task: Task, leader_offset_m: np.ndarray, style: OperatorStyle = OperatorStyle(),
                  rng: np.random.Generator | None = None, cfg: OperatorConfig | None = None
                  ) -> tuple[ScriptedOperator, list[np.ndarray]]:
    """The scripted operator for a task and its template strokes in surface coordinates (u, v) [m]."""
    cfg = operator_config(task) if cfg is None else cfg
    frame = task.frame
    if task.kind == "write":
        strokes = [s for _, letter in writing_letters(task.text, task.repetitions, style) for s in letter]
        plan = stroke_plan(strokes, cfg, style)
    else:
        strokes, pieces = wiping_strokes(task.repetitions, style)
        plan = stroke_plan(strokes, cfg, style, pieces)
    _check_strokes_reachable(task, frame, strokes, cfg)
    return ScriptedOperator(plan, frame, leader_offset_m, cfg, style, rng), strokes


def check_reachable(task: Task, style: OperatorStyle = OperatorStyle()) -> None:
    """ValueError if the task's strokes leave the follower's workspace (before anything is simulated)."""
    make_operator(task, np.zeros(3), style)


def _check_strokes_reachable(task: Task, frame, strokes: list[np.ndarray], cfg: OperatorConfig) -> None:
    """Every stroke point on the surface and at lift height must be inside the follower's joint ranges."""
    surface_w = task.paper_height_mm / 1000 if task.kind == "write" else 0.0
    what = f"text {task.text!r}" if task.kind == "write" else "the wiping pattern"
    for stroke in strokes:
        worst = float(np.abs(stroke).max())
        if worst > task.surface_half_size_m:
            raise ValueError(f"{what} does not fit on the {'paper' if task.kind == 'write' else 'board'}: it reaches "
                             f"{1000 * worst:.0f} mm from the centre, the surface ends at "
                             f"{1000 * task.surface_half_size_m:.0f} mm")
        for u, v in stroke[::4]:
            for w in (surface_w, surface_w + cfg.lift_m):
                try:
                    inverse(frame.to_world([u, v, w]))
                except ValueError as e:
                    raise ValueError(f"{what} does not fit the workspace: {e}") from None


def demonstrate(task: Task, gains: Gains, style: OperatorStyle = OperatorStyle(), rng: np.random.Generator | None = None,
                max_seconds: float | None = None, sensor_noise_rad: float = 0.0, cfg: OperatorConfig | None = None,
                mode: str = "bilateral", dart_force_n: float = 0.0) -> tuple[dict, ScriptedOperator, list]:
    """Run one demonstration to the end of the operator's plan (or max_seconds); returns the recorded arrays.
    mode "bilateral" is 4ch teleoperation; "direct" is direct teaching: the hand moves the follower itself, whose
    motors only carry its weight. dart_force_n > 0 pushes the follower's tool with a random force of that standard
    deviation (below 2 Hz, in the surface's plane) while the operator corrects through the leader (DART-style
    recovery data)."""
    rig = Rig(task.scene, gains, mode, sensor_noise_rad=sensor_noise_rad, rng=rng)
    operator, strokes = make_operator(task, rig.leader_offset_m, style, rng, cfg)
    q0 = inverse(operator.start_position_m)
    rig.reset(q0)
    limit = operator.max_steps if max_seconds is None else min(operator.max_steps, int(round(max_seconds * 1000)))
    rec = Recording(limit)
    pushes = None
    if dart_force_n > 0:
        if rng is None:
            raise ValueError("dart_force_n > 0 needs an rng")
        plane = OperatorStyle(path_noise_m=1.0).hand_noise(rng, limit + 1, 1e-3)  # unit-std, < 2 Hz, (u, v)
        pushes = dart_force_n * (plane @ task.frame.basis[:2])
    while rec.steps < limit and not operator.done:
        rig.tick(operator, None if pushes is None else pushes[rec.steps])
        rec.record(rig, operator.phase, operator.stroke)
    return rec.arrays(), operator, strokes
