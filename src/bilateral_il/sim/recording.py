"""A preallocated 1 kHz log of one rig run: what a real robot measures plus the simulator's ground truth."""

from __future__ import annotations

import numpy as np

from .rig import Rig

# columns of one tick's row
_STATE = slice(0, 18)  # the observers' state rows θ, ω, τ̂ for [leader; follower] (or [command; follower])
_TIP, _FN, _TRUE, _HAND, _PHASE, _STROKE = slice(18, 21), 21, slice(22, 25), slice(25, 28), 28, 29
_WIDTH = 30


class Recording:
    """Fill with `record(rig, phase, stroke)` once per tick; read with `arrays()`."""

    def __init__(self, max_steps: int):
        self._rows = np.zeros((max_steps, _WIDTH))
        self.steps = 0

    def record(self, rig: Rig, phase: int = 0, stroke: int = -1, command: np.ndarray | None = None) -> None:
        row = self._rows[self.steps]
        obs = rig.controller.observers
        if obs.n == 6:
            row[_STATE] = obs.S[:18]  # the (3, 6) state [θ; ω; τ̂], flat
        else:  # follower alone: the leader slots hold the command it was given (none in direct teaching)
            state = row[_STATE].reshape(3, 6)
            state[:, 3:] = obs.state
            if obs.command.size == 9:
                state[:, :3] = obs.command.reshape(3, 3).T
        row[_TIP] = rig.follower_tip_pos
        row[_FN] = rig.normal_force_n
        row[_TRUE] = rig.reaction_torque_true
        row[_HAND] = rig.hand_force
        row[_PHASE] = phase
        row[_STROKE] = stroke
        self.steps += 1

    def arrays(self, dt_s: float = 1e-3) -> dict[str, np.ndarray]:
        """Named arrays; states are (T, 9) in the j1.pos, j1.vel, j1.torque, j2.pos, … order."""
        r = self._rows[:self.steps]
        s = r[:, _STATE].reshape(-1, 3, 2, 3)  # (T, quantity θ/ω/τ, arm, joint)
        interleave = lambda arm: s[:, :, arm, :].transpose(0, 2, 1).reshape(-1, 9)  # noqa: E731
        return {
            "time_s": np.arange(self.steps) * dt_s,
            "leader": interleave(0),
            "follower": interleave(1),
            "tip_pos_m": r[:, _TIP].copy(),
            "normal_force_n": r[:, _FN].copy(),
            "reaction_torque_true_nm": r[:, _TRUE].copy(),
            "hand_force_n": r[:, _HAND].copy(),
            "phase": r[:, _PHASE].astype(np.int8),
            "stroke": r[:, _STROKE].astype(np.int16),
        }
