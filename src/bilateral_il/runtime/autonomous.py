"""Autonomous operation on the simulated follower: the policy at 50 Hz, the autonomous 4ch follower law at 1 kHz
with the predicted leader angle, velocity and torque as its command (spec §4.2), held or linearly interpolated
between policy steps. A watchdog ends the episode as failed, and says why, on a NaN, a torque limit held too long,
or a command outside the joint range.

`horizontal_lag_ms` (an option beyond the paper) shapes the command: the angles sent put the tip where the
prediction of that many ms earlier put it horizontally, at the present prediction's height; velocities and torques
as predicted. In teleoperation and in closed loop the follower's ink comes out larger than its commanded path
(docs/closed-loop.md, "Command timing"). `tangential_force_scale` (an option beyond the paper, writing) scales the
part of the predicted torque that is a tip force in the paper's plane: that force, which moved both arms in the
demonstration, pushes the follower alone past its command (replayed demonstrations at 0.7: ink 0.98-1.02x the
leader's path, 1.06-1.10x at 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import Gains
from ..sim import Rig, SceneConfig, forward, inverse
from ..sim.kinematics import jacobian
from ..sim.recording import Recording
from ..sim.scene import JOINT_RANGE_RAD

TICKS_PER_STEP = 20  # 1 ms control under the 20 ms model period
MAX_HORIZONTAL_LAG_MS = 100.0  # five model periods (replayed demonstrations write at the command's size at 40)
SATURATION_LIMIT_S = 1.0  # spec §5.2: warn if |τ^m| stays at the limit for more than 1 s; here the run ends
JOINT_RANGE_MARGIN_RAD = 0.05  # commands a little beyond the range are still the model's business
MAX_TANGENTIAL_FORCE_SCALE = 2.0  # 0 drops the predicted drag, 1 is the paper; a bound, not a measured limit


def check_horizontal_lag(horizontal_lag_ms: float) -> None:
    if not 0.0 <= horizontal_lag_ms <= MAX_HORIZONTAL_LAG_MS:
        raise ValueError(f"horizontal_lag_ms must lie in [0, {MAX_HORIZONTAL_LAG_MS:g}], got {horizontal_lag_ms}")


def check_tangential_force_scale(scale: float, scene: SceneConfig) -> None:
    if not 0.0 <= scale <= MAX_TANGENTIAL_FORCE_SCALE:
        raise ValueError(f"tangential_force_scale must lie in [0, {MAX_TANGENTIAL_FORCE_SCALE:g}], got {scale}")
    if scale != 1.0 and scene.tool != "pen":
        raise ValueError("tangential_force_scale is for writing on the level paper; the tilted board keeps 1")


@dataclass(frozen=True)
class Perturbation:
    """What a real rig would vary between trials (spec §12 point 11)."""

    start_offset_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sensor_noise_rad: float = 0.0
    stiffness_scale: float = 1.0
    """Paper-pad stiffness multiplier."""
    friction_scale: float = 1.0

    @staticmethod
    def sample(rng: np.random.Generator) -> "Perturbation":
        return Perturbation(tuple(float(x) for x in rng.normal(0, 0.002, 3)), 2e-4,
                            float(rng.uniform(0.95, 1.05)), float(rng.uniform(0.95, 1.05)))


def perturbed_scene(scene: SceneConfig, p: Perturbation) -> SceneConfig:
    mu = scene.surface_friction * p.friction_scale
    return SceneConfig(scene.paper_height_mm, scene.tilt_deg, scene.pad_stiffness_n_per_m * p.stiffness_scale, mu)


class AutonomousRig:
    """The follower alone, advanced one model period at a time: `advance(leader_command)` runs the 1 kHz law for
    20 ticks toward the command (interpolated from the previous one, or held), records every tick, and returns the
    watchdog's reason to stop (None while all is well)."""

    def __init__(self, scene: SceneConfig, gains: Gains, q0: np.ndarray, max_steps: int,
                 perturbation: Perturbation = Perturbation(), rng: np.random.Generator | None = None,
                 interpolate: bool = True, horizontal_lag_ms: float = 0.0, tangential_force_scale: float = 1.0):
        check_horizontal_lag(horizontal_lag_ms)
        check_tangential_force_scale(tangential_force_scale, scene)
        self._tangential_scale = tangential_force_scale
        self._shaped = np.zeros(9)
        self.rig = Rig(perturbed_scene(scene, perturbation), gains, "autonomous",
                       sensor_noise_rad=perturbation.sensor_noise_rad, rng=rng if perturbation.sensor_noise_rad else None)
        self.rig.reset(np.asarray(q0, float) + np.asarray(perturbation.start_offset_rad))
        self.recording = Recording(max_steps)
        self.interpolate = interpolate
        self.state = np.zeros(9)
        self.rig.follower_state(self.state)
        self._previous = self.state.copy()  # the leader starts where the follower is
        self._lag_periods = horizontal_lag_ms / TICKS_PER_STEP
        # the predicted angles of the last periods, newest last; before the first, where the follower starts
        self._predicted = np.repeat(self.state[None, 0::3], int(np.ceil(self._lag_periods)) + 1, axis=0)
        self._sent = np.zeros(9)
        self._saturated = 0
        self._lo = JOINT_RANGE_RAD[:, 0] - JOINT_RANGE_MARGIN_RAD
        self._hi = JOINT_RANGE_RAD[:, 1] + JOINT_RANGE_MARGIN_RAD
        self._limit = self.rig.follower_arm.torque_limit_nm - 1e-9

    @property
    def ticks(self) -> int:
        return self.recording.steps

    def advance(self, target: np.ndarray) -> str | None:
        t_s = self.ticks / 1000
        if not np.all(np.isfinite(target)):
            return f"the policy returned a non-finite command at t = {t_s:.2f} s"
        angles = target[0::3]
        outside = (angles < self._lo) | (angles > self._hi)
        if outside.any():
            j = int(np.argmax(outside))
            return (f"command j{j + 1}.pos {angles[j]:.3f} rad at t = {t_s:.2f} s is outside the joint range "
                    f"{JOINT_RANGE_RAD[j].tolist()}")
        if self._lag_periods:
            target = self._lagged(target)
        if self._tangential_scale != 1.0:
            target = self._scaled_tangential(target)
        start, cmd, obs = self._previous, self.rig.controller.command, self.rig.controller.observers
        for k in range(TICKS_PER_STEP):
            if self.recording.steps >= len(self.recording._rows):
                break
            if self.interpolate:  # linear from the last command to the new one over the 20 ms (spec §12 point 8)
                cmd[:] = start + (k + 1) / TICKS_PER_STEP * (target - start)
            else:
                cmd[:] = target
            self.rig.tick()
            self.recording.record(self.rig)
            self._saturated = self._saturated + 1 if np.any(np.abs(obs.tau_motor) >= self._limit) else 0
            if self._saturated > SATURATION_LIMIT_S * 1000:
                return f"the motors were at their torque limit for {SATURATION_LIMIT_S:g} s (until t = {self.ticks / 1000:.2f} s)"
            if not np.isfinite(obs.theta).all():
                return f"the simulation diverged at t = {self.ticks / 1000:.2f} s"
        self._previous = np.array(target, float)
        self.rig.follower_state(self.state)
        return None

    def _lagged(self, target: np.ndarray) -> np.ndarray:
        """The command with its angles moved to the horizontal place of the prediction `_lag_periods` ago."""
        p = self._predicted
        p[:-1] = p[1:]
        p[-1] = target[0::3]
        back = len(p) - 1 - self._lag_periods  # fractional index into p
        i = int(np.floor(back))
        earlier = p[i] + (back - i) * (p[i + 1] - p[i])  # a lag > 0 keeps back below the newest index
        tip = forward(earlier)
        tip[2] = forward(target[0::3])[2]
        sent = self._sent
        sent[:] = target
        try:
            sent[0::3] = inverse(tip)
        except ValueError:  # out of reach (the watchdog has checked the prediction): send the prediction
            pass
        return sent

    def _scaled_tangential(self, target: np.ndarray) -> np.ndarray:
        """The command with the tip force in the paper's plane that its torques stand for scaled (the normal part,
        the press, as predicted)."""
        shaped = self._shaped
        shaped[:] = target
        jt = jacobian(target[0::3]).T  # τ = Jᵀ·f
        try:
            force = np.linalg.solve(jt, target[2::3])
        except np.linalg.LinAlgError:  # a singular pose (the watchdog has checked the range): as predicted
            return shaped
        force[:2] *= self._tangential_scale
        shaped[2::3] = jt @ force
        return shaped


def run_autonomous(policy, scene: SceneConfig, gains: Gains, q0: np.ndarray, duration_s: float,
                   perturbation: Perturbation = Perturbation(), rng: np.random.Generator | None = None,
                   interpolate: bool = True, horizontal_lag_ms: float = 0.0,
                   tangential_force_scale: float = 1.0) -> tuple[dict, str | None]:
    """Returns the 1 kHz recording and the watchdog's reason to stop (None when the run finished)."""
    ticks = int(round(duration_s * 1000))
    auto = AutonomousRig(scene, gains, q0, ticks, perturbation, rng, interpolate, horizontal_lag_ms,
                         tangential_force_scale)
    policy.reset()
    reason, t = None, 0
    while auto.ticks < ticks and reason is None:
        reason = auto.advance(policy.step(auto.state, t))
        t += 1
    return auto.recording.arrays(), reason
