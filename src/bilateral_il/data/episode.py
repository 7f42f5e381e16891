"""One episode of bilateral data: leader and follower state at the recording rate, optional simulator ground truth,
and the metadata that says where it came from. Plain numpy; the store, importers and preprocessing share it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

QUANTITIES = ("pos", "vel", "torque")
UNITS = {"pos": "rad", "vel": "rad/s", "torque": "N·m"}
# simulator ground truth, kept apart from what a real robot measures: name -> (unit, width or None for a scalar)
SIM_CHANNELS = {
    "tip_pos": ("m", 3),
    "normal_force": ("N", None),
    "reaction_torque": ("N·m", "joints"),
    "hand_force": ("N", 3),
    "phase": ("operator phase code", None),
    "stroke": ("template stroke index, -1 when none", None),
}


def channel_names(n_joints: int) -> list[str]:
    """j1.pos, j1.vel, j1.torque, j2.pos, … (the LeRobot/OpenArm convention)."""
    return [f"j{j + 1}.{q}" for j in range(n_joints) for q in QUANTITIES]


def channel_units(n_joints: int) -> list[str]:
    return [UNITS[q] for _ in range(n_joints) for q in QUANTITIES]


@dataclass
class Episode:
    """follower = observation.state, leader = action; both (T, 3·joints) in the j1.pos, j1.vel, j1.torque order."""

    fps: float
    follower: np.ndarray
    leader: np.ndarray
    task: str
    """A sentence: "write B at paper height 45 mm"."""
    meta: dict = field(default_factory=dict)
    """condition, seed, gains, operator style, software version, source file, …"""
    sim: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.follower = np.asarray(self.follower, float)
        self.leader = np.asarray(self.leader, float)
        if self.follower.ndim != 2 or self.follower.shape[1] % 3 or self.follower.shape != self.leader.shape:
            raise ValueError(f"follower {self.follower.shape} and leader {self.leader.shape} must both be "
                             "(T, 3·joints) with the same shape")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")

    @property
    def n_joints(self) -> int:
        return self.follower.shape[1] // 3

    @property
    def length(self) -> int:
        return self.follower.shape[0]

    @property
    def duration_s(self) -> float:
        return self.length / self.fps

    def view(self, arm: str, quantity: str) -> np.ndarray:
        """(T, joints) of one quantity, e.g. view("follower", "pos")."""
        return getattr(self, arm)[:, QUANTITIES.index(quantity)::3]


def from_recording(arrays: dict, task: str, meta: dict, fps: float = 1000.0) -> Episode:
    """An Episode from the simulator's Recording arrays."""
    sim = {"tip_pos": arrays["tip_pos_m"], "normal_force": arrays["normal_force_n"],
           "reaction_torque": arrays["reaction_torque_true_nm"], "hand_force": arrays["hand_force_n"],
           "phase": arrays["phase"], "stroke": arrays["stroke"]}
    return Episode(fps, arrays["follower"], arrays["leader"], task, meta, sim)
