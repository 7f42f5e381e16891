"""Identify what the controller needs (ArmModel) from the MuJoCo model, as one would on a real robot."""

from __future__ import annotations

import mujoco
import numpy as np

from ..control import ArmModel
from .scene import JOINT_RANGE_RAD, START_POSE_RAD


def identify_arm(model: mujoco.MjModel, prefix: str, q0: np.ndarray = START_POSE_RAD, samples: int = 64,
                 seed: int = 0) -> ArmModel:
    """J_n = diag M(q₀) (spec §5.1); gravity coefficients by least squares on qfrc_bias at rest (spec §6.6);
    friction from the joints' damping and frictionloss; torque limit from the actuators' ctrlrange."""
    dofs = np.array([model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}_j{i}")]
                     for i in (1, 2, 3)])
    qadr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}_j{i}")]
                     for i in (1, 2, 3)])
    data = mujoco.MjData(model)
    data.qpos[qadr] = q0
    mujoco.mj_forward(model, data)
    full_m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full_m)  # MuJoCo 4 API (spec §12 point 2)
    inertia = tuple(float(full_m[d, d]) for d in dofs)

    rng = np.random.default_rng(seed)
    rows, rhs = [], []
    for _ in range(samples):
        q = rng.uniform(JOINT_RANGE_RAD[:, 0], JOINT_RANGE_RAD[:, 1])
        data.qpos[qadr] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        c2, s2, c23, s23 = np.cos(q[1]), np.sin(q[1]), np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
        rows += [[c2, s2, c23, s23], [0.0, 0.0, c23, s23]]
        rhs += [data.qfrc_bias[dofs[1]], data.qfrc_bias[dofs[2]]]
    coeffs, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)

    act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}_m{i}") for i in (1, 2, 3)]
    return ArmModel(
        nominal_inertia=inertia,
        torque_limit_nm=float(model.actuator_ctrlrange[act, 1].min()),
        viscous=float(model.dof_damping[dofs].mean()),
        coulomb_nm=float(model.dof_frictionloss[dofs].mean()),
        gravity=tuple(float(c) for c in coeffs),
    )
