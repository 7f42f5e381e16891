"""The simulated rig: MuJoCo physics under the 4ch controller, seen as a real rig is (encoders in, torques out).

One tick (spec §2.3, §9): physics position stage → sense quantised angles → the hand hook sets the operator's
force → controller (PD/force law, DOB, RFOB) → apply τ^m and the hand force → physics step → ground truth.
"""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np

from ..control import AutonomousController, BilateralController, Gains, GravityCompensation
from .identify import identify_arm
from .scene import LEADER_OFFSET_M, START_POSE_RAD, SceneConfig, build_model

PHYSICS = f"MuJoCo {mujoco.__version__}"  # recorded with each demonstration: a release can move the contacts

ENCODER_RESOLUTION_RAD = 4e-4  # Touch: 0.055 mm at a 0.13 m radius (spec §2.2)
_CONTACT_TYPES = (mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS, mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL,
                  mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC)


class Hand(Protocol):
    """Whatever pushes on the leader's stylus (the scripted operator, a test's constant force)."""

    def force(self, rig: "Rig", out: np.ndarray) -> None:
        """Write the Cartesian force on the held tip [N] (3,) into out."""


MODES = ("bilateral", "autonomous", "direct")


class Rig:
    """Leader and follower (mode "bilateral"), the follower alone under the autonomous law ("autonomous"), or the
    follower alone moved by the hand with gravity compensation only ("direct" teaching)."""

    def __init__(self, scene: SceneConfig, gains: Gains, mode: str = "bilateral",
                 encoder_resolution_rad: float = ENCODER_RESOLUTION_RAD, sensor_noise_rad: float = 0.0,
                 rng: np.random.Generator | None = None):
        if mode not in MODES:
            raise ValueError(f"rig mode must be one of {MODES}, got {mode!r}")
        if sensor_noise_rad > 0 and rng is None:
            raise ValueError("sensor_noise_rad > 0 needs an rng")
        self.scene, self.gains, self.mode = scene, gains, mode
        bilateral = mode == "bilateral"
        self.model = build_model(scene, with_leader=bilateral)
        self.data = mujoco.MjData(self.model)
        m, d = self.model, self.data
        if abs(m.opt.timestep - gains.control_period_s) > 1e-12:
            raise ValueError(f"physics step {m.opt.timestep} s must equal the control period {gains.control_period_s} s")
        self.follower_arm = identify_arm(m, "follower")
        n = 6 if bilateral else 3
        if bilateral:
            self.leader_arm = identify_arm(m, "leader")
            self.controller = BilateralController(gains, self.leader_arm, self.follower_arm)
        else:
            self.leader_arm = None
            controller = GravityCompensation if mode == "direct" else AutonomousController
            self.controller = controller(gains, self.follower_arm)
        self._n = n
        self._res = encoder_resolution_rad
        self._noise = sensor_noise_rad
        self._rng = rng
        self.theta_measured = np.zeros(n)
        self._noise_buf = np.zeros(n)
        site = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
        self.follower_tip_pos = d.site_xpos[site("follower_tip")]  # views into MjData stay valid
        self._follower_tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "follower_tool")
        self._follower_dofs = slice(n - 3, n)
        self.hand_force = np.zeros(3)
        self._hand_held = bilateral or mode == "direct"
        if self._hand_held:  # the hand holds the leader's stylus, or in direct teaching the follower's tool
            held = "leader" if bilateral else "follower"
            self._hand_site = site(f"{held}_tip")
            self._hand_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{held}_tool")
            self.hand_tip_pos = d.site_xpos[self._hand_site]
            self.hand_tip_vel = np.zeros(3)
            self._jacp = np.zeros((3, m.nv))
        self._zero3 = np.zeros(3)
        # views into MjData made once: attribute access on MjData builds a new array object each time
        self._qpos = d.qpos[:n]
        self._qvel = d.qvel
        self._ctrl = d.ctrl[:n]
        self._qfrc_applied = d.qfrc_applied
        for g in range(m.ngeom):  # _ground_truth reads 3 constraint rows per contact (elliptic cone, condim 3)
            if m.geom_contype[g] and m.geom_condim[g] != 3:
                raise ValueError("every colliding geom must have condim 3")
        self.normal_force_n = 0.0
        self.reaction_torque_true = np.zeros(3)
        self.reset()

    # -- state -------------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return float(self.data.time)

    @property
    def leader_offset_m(self) -> np.ndarray:
        """Where the hand's body sits relative to the follower's frame: the leader's base offset (same joint angles,
        same relative tip position), or zero in direct teaching."""
        return LEADER_OFFSET_M if self.mode == "bilateral" else np.zeros(3)

    def reset(self, q_follower: np.ndarray = START_POSE_RAD, q_leader: np.ndarray | None = None) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = np.asarray(q_follower, float)
        if self.mode == "bilateral":
            d.qpos[:6] = np.concatenate([q if q_leader is None else q_leader, q])
        else:
            d.qpos[:3] = q
        mujoco.mj_forward(m, d)
        self._measure()
        self.controller.reset(self.theta_measured)
        self.normal_force_n = 0.0
        self.reaction_torque_true[:] = 0.0
        self.hand_force[:] = 0.0
        if self._hand_held:
            self._update_hand_tip_vel()

    def _measure(self) -> None:
        """Encoder reading: optional Gaussian noise, then quantisation to the resolution (spec §2.2)."""
        th = self.theta_measured
        th[:] = self._qpos
        if self._noise > 0:
            self._rng.standard_normal(out=self._noise_buf)
            self._noise_buf *= self._noise
            th += self._noise_buf
        th /= self._res
        np.rint(th, out=th)
        th *= self._res

    def _update_hand_tip_vel(self) -> None:
        mujoco.mj_jacSite(self.model, self.data, self._jacp, None, self._hand_site)
        np.dot(self._jacp, self._qvel, out=self.hand_tip_vel)

    # -- the 1 ms tick -----------------------------------------------------------------------------------------
    def tick(self, hand: Hand | None = None, push: np.ndarray | None = None) -> None:
        """One 1 ms tick; `push` is an optional extra force on the follower's tool tip [N] (3,), a disturbance such
        as the DART-style perturbation of a demonstration."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)  # kinematics and contacts at the current state
        self._measure()
        held = self._hand_held and hand is not None
        if held:
            self._update_hand_tip_vel()
            hand.force(self, self.hand_force)
        self._ctrl[:] = self.controller.step(self.theta_measured)
        self._qfrc_applied[:] = 0.0  # mj_applyFT adds to its target
        if held:
            mujoco.mj_applyFT(m, d, self.hand_force, self._zero3, self.hand_tip_pos, self._hand_body,
                              self._qfrc_applied)
        if push is not None:
            mujoco.mj_applyFT(m, d, push, self._zero3, self.follower_tip_pos, self._follower_tool, self._qfrc_applied)
        mujoco.mj_step2(m, d)
        self._ground_truth()

    def _ground_truth(self) -> None:
        """Contact normal force and τ_f^true = −J_cᵀ f_c on the follower's joints (spec §6.5), from the contact rows
        of the constraint solution (not qfrc_constraint, which also holds limits and friction loss)."""
        d = self.data
        ncon = d.ncon
        if ncon == 0:
            self.normal_force_n = 0.0
            self.reaction_torque_true[:] = 0.0
            return
        # Contact rows come last in the constraint list, 3 per contact (elliptic cone, condim 3: normal, 2 tangents).
        nv, nefc = self.model.nv, d.nefc
        first = nefc - 3 * ncon
        force = d.efc_force[first:nefc]
        jac = d.efc_J[first * nv:nefc * nv].reshape(3 * ncon, nv)[:, self._follower_dofs]
        np.dot(force, jac, out=self.reaction_torque_true)
        np.negative(self.reaction_torque_true, out=self.reaction_torque_true)
        self.normal_force_n = float(force[0::3].sum())

    # -- what a robot reports ----------------------------------------------------------------------------------
    def leader_state(self, out: np.ndarray) -> None:
        """(θ, ω, τ̂) per joint, interleaved as j1.pos, j1.vel, j1.torque, … (9,)."""
        obs = self.controller.observers
        out[0::3], out[1::3], out[2::3] = obs.theta[:3], obs.omega[:3], obs.tau_reac[:3]

    def follower_state(self, out: np.ndarray) -> None:
        obs = self.controller.observers
        s = self._follower_dofs
        out[0::3], out[1::3], out[2::3] = obs.theta[s], obs.omega[s], obs.tau_reac[s]
