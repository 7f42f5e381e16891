"""Closed-form kinematics of the simulated Touch-class arm (tip site in the arm's own base frame, world axes)."""

from __future__ import annotations

import numpy as np

from .scene import FOREARM_M, JOINT_RANGE_RAD, SHOULDER_HEIGHT_M, TOOL_TIP_M, UPPER_ARM_M

_L2 = FOREARM_M + TOOL_TIP_M  # elbow to tool tip: the tool is welded in line with the forearm


def forward(q: np.ndarray) -> np.ndarray:
    """Tip position (..., 3) for joint angles q = (yaw, shoulder, elbow) (..., 3) [rad]."""
    q = np.asarray(q, float)
    t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
    r = UPPER_ARM_M * np.cos(t2) + _L2 * np.cos(t2 + t3)
    z = SHOULDER_HEIGHT_M - UPPER_ARM_M * np.sin(t2) - _L2 * np.sin(t2 + t3)
    return np.stack([r * np.cos(t1), r * np.sin(t1), z], axis=-1)


def jacobian(q: np.ndarray) -> np.ndarray:
    """d(tip position)/d(joint angles) (..., 3, 3) at q (..., 3): the map from joint velocities to the tip's, and
    through its transpose from a force at the tip to joint torques."""
    q = np.asarray(q, float)
    t1, t2, t3 = q[..., 0], q[..., 1], q[..., 2]
    r = UPPER_ARM_M * np.cos(t2) + _L2 * np.cos(t2 + t3)
    dr2, dr3 = -UPPER_ARM_M * np.sin(t2) - _L2 * np.sin(t2 + t3), -_L2 * np.sin(t2 + t3)
    c, s = np.cos(t1), np.sin(t1)
    rows = [[-r * s, dr2 * c, dr3 * c],
            [r * c, dr2 * s, dr3 * s],
            [np.zeros_like(r), -r, -_L2 * np.cos(t2 + t3)]]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def inverse(p: np.ndarray) -> np.ndarray:
    """Joint angles (..., 3) for tip positions (..., 3) (elbow-down branch, θ3 > 0); ValueError where the arm
    cannot reach."""
    p = np.asarray(p, float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    r, dz = np.hypot(x, y), SHOULDER_HEIGHT_M - z
    c3 = (r * r + dz * dz - UPPER_ARM_M**2 - _L2**2) / (2 * UPPER_ARM_M * _L2)
    if np.any(np.abs(c3) > 1.0):
        raise ValueError(f"tip position {np.round(p, 4).tolist()} m is out of the arm's reach")
    t3 = np.arccos(c3)
    t2 = np.arctan2(dz, r) - np.arctan2(_L2 * np.sin(t3), UPPER_ARM_M + _L2 * np.cos(t3))
    q = np.stack([np.arctan2(y, x), t2, t3], axis=-1)
    if np.any(q < JOINT_RANGE_RAD[:, 0]) or np.any(q > JOINT_RANGE_RAD[:, 1]):
        raise ValueError(f"tip position {np.round(p, 4).tolist()} m needs joint angles {np.round(q, 3).tolist()} rad "
                         f"outside the joint ranges {JOINT_RANGE_RAD.tolist()}")
    return q
