"""Autonomous operation on the simulated follower: the policy at 50 Hz, the autonomous 4ch follower law at 1 kHz
with the predicted leader angle, velocity and torque as its command (spec §4.2), held or linearly interpolated
between policy steps. A watchdog ends the episode as failed, and says why, on a NaN, a torque limit held too long,
or a command outside the joint range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import Gains
from ..sim import Rig, SceneConfig
from ..sim.recording import Recording
from ..sim.scene import JOINT_RANGE_RAD

TICKS_PER_STEP = 20  # 1 ms control under the 20 ms model period
SATURATION_LIMIT_S = 1.0  # spec §5.2: warn if |τ^m| stays at the limit for more than 1 s; here the run ends
JOINT_RANGE_MARGIN_RAD = 0.05  # commands a little beyond the range are still the model's business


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


def run_autonomous(policy, scene: SceneConfig, gains: Gains, q0: np.ndarray, duration_s: float,
                   perturbation: Perturbation = Perturbation(), rng: np.random.Generator | None = None,
                   interpolate: bool = True) -> tuple[dict, str | None]:
    """Returns the 1 kHz recording and the watchdog's reason to stop (None when the run finished)."""
    rig = Rig(perturbed_scene(scene, perturbation), gains, "autonomous",
              sensor_noise_rad=perturbation.sensor_noise_rad, rng=rng if perturbation.sensor_noise_rad else None)
    rig.reset(np.asarray(q0, float) + np.asarray(perturbation.start_offset_rad))
    policy.reset()
    steps = int(round(duration_s * 1000))
    rec = Recording(steps)
    state = np.zeros(9)
    cmd = rig.controller.command
    previous = None
    saturated = 0
    lo, hi = JOINT_RANGE_RAD[:, 0] - JOINT_RANGE_MARGIN_RAD, JOINT_RANGE_RAD[:, 1] + JOINT_RANGE_MARGIN_RAD
    limit = rig.follower_arm.torque_limit_nm - 1e-9
    reason = None
    for k in range(steps):
        if k % TICKS_PER_STEP == 0:
            rig.follower_state(state)
            target = policy.step(state, k // TICKS_PER_STEP)
            if not np.all(np.isfinite(target)):
                reason = f"the policy returned a non-finite command at t = {k / 1000:.2f} s"
                break
            angles = target[0::3]
            if np.any(angles < lo) or np.any(angles > hi):
                j = int(np.argmax((angles < lo) | (angles > hi)))
                reason = (f"command j{j + 1}.pos {angles[j]:.3f} rad at t = {k / 1000:.2f} s is outside the joint range "
                          f"{JOINT_RANGE_RAD[j].tolist()}")
                break
            start = state.copy() if previous is None else previous
            previous = target
        if interpolate:  # linear from the last command to the new one over the 20 ms step (spec §12 point 8)
            a = (k % TICKS_PER_STEP + 1) / TICKS_PER_STEP
            cmd[:] = start + a * (target - start)
        else:
            cmd[:] = target
        rig.tick()
        rec.record(rig)
        saturated = saturated + 1 if np.any(np.abs(rig.controller.observers.tau_motor) >= limit) else 0
        if saturated > SATURATION_LIMIT_S * 1000:
            reason = f"the motors were at their torque limit for {SATURATION_LIMIT_S:g} s (until t = {k / 1000:.2f} s)"
            break
        if not np.isfinite(rig.controller.observers.theta).all():
            reason = f"the simulation diverged at t = {k / 1000:.2f} s"
            break
    return rec.arrays(), reason
