"""Gymnasium environments on the simulated follower, so that other learners (for example a reinforcement-learned
upper layer, as the paper's discussion proposes) can drive the same rig.

observation = the follower state (θ, ω, τ per joint, SI) at 50 Hz; action = the leader command for the next step
(the same 9 values), run through the autonomous 4ch follower law at 1 kHz inside each step; reward 0 (bring your
own); the episode ends after the demonstration's duration or on the watchdog, and then `info["is_success"]` is the
task judge's verdict (with its reasons in `info["judge"]`). `interpolate` and `horizontal_lag_ms` shape the command
as `bil eval` does (runtime/autonomous.py).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from .control import preset
from .evaluation.evaluate import judge
from .operator import Task, make_operator
from .runtime.autonomous import AutonomousRig, Perturbation, check_horizontal_lag
from .sim import inverse


class BilateralEnv(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self, task: str = "write", text: str = "B", repetitions: int = 1, paper_height_mm: float = 45.0,
                 tilt_deg: float = 10.0, duration_s: float = 12.0, gains: str = "sim", perturb: bool = True,
                 interpolate: bool = True, horizontal_lag_ms: float = 0.0):
        condition = {"paper_height_mm": paper_height_mm} if task == "write" else {"tilt_deg": tilt_deg}
        self.task = Task(task, text, repetitions, **condition)
        self.gains, self.duration_s, self.perturb = preset(gains), duration_s, perturb
        check_horizontal_lag(horizontal_lag_ms)  # at make(), not first at reset()
        self.interpolate, self.horizontal_lag_ms = interpolate, horizontal_lag_ms
        operator, self.strokes = make_operator(self.task, np.zeros(3))
        self.q0 = inverse(operator.start_position_m)
        self.observation_space = spaces.Box(-np.inf, np.inf, (9,), np.float64)
        self.action_space = spaces.Box(-np.inf, np.inf, (9,), np.float64)
        self._rig: AutonomousRig | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        perturbation = Perturbation.sample(self.np_random) if self.perturb else Perturbation()
        self._rig = AutonomousRig(self.task.scene, self.gains, self.q0, int(round(self.duration_s * 1000)),
                                  perturbation, self.np_random, self.interpolate, self.horizontal_lag_ms)
        return self._rig.state.copy(), {}

    def step(self, action):
        reason = self._rig.advance(np.asarray(action, float))
        done = reason is not None or self._rig.ticks >= int(round(self.duration_s * 1000))
        info = {"watchdog": reason}
        if done:
            verdict = judge(self.task, self._rig.recording.arrays(), self.strokes)
            info.update(is_success=bool(verdict["success"] and reason is None), judge=verdict)
        return self._rig.state.copy(), 0.0, done, False, info


ENVS = {"bilateral_il/WriteB-v0": {"task": "write", "text": "B"},
        "bilateral_il/WriteABC-v0": {"task": "write", "text": "ABC", "duration_s": 26.0},
        "bilateral_il/Wipe-v0": {"task": "wipe", "duration_s": 30.0}}
for _id, _kwargs in ENVS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(_id, entry_point="bilateral_il.envs:BilateralEnv", kwargs=_kwargs)
