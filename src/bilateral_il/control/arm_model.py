"""What the controller knows about one arm: nominal inertia, torque limit, friction and gravity models.

A real robot supplies identified values; the simulator identifies them from its MuJoCo model (sim/identify.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ArmModel:
    """Per-joint parameters of a 3-DOF yaw-pitch-pitch arm (Touch class)."""

    nominal_inertia: tuple[float, float, float]
    """J_n per joint [kg·m²] (spec §5.1: diag M(q₀))."""
    torque_limit_nm: float = 0.45
    """Motor torque limit per joint [N·m] (Touch peak, spec §5.2)."""
    viscous: float = 1e-3
    """D, viscous friction [N·m·s/rad]."""
    coulomb_nm: float = 2e-3
    """F_c, Coulomb friction [N·m]."""
    coulomb_smoothing_rad_s: float = 0.02
    """ε of F_c·tanh(ω/ε) [rad/s]."""
    gravity: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """(a2, b2, a3, b3) of τ_g2 = a2 cos θ2 + b2 sin θ2 + τ_g3, τ_g3 = a3 cos(θ2+θ3) + b3 sin(θ2+θ3) [N·m];
    exact for any yaw-pitch-pitch chain with a vertical yaw axis (spec §2.3 gravity model)."""

    def __post_init__(self):
        if len(self.nominal_inertia) != 3 or min(self.nominal_inertia) <= 0:
            raise ValueError(f"nominal_inertia must be 3 positive values, got {self.nominal_inertia}")
        if self.torque_limit_nm <= 0:
            raise ValueError(f"torque_limit_nm must be > 0, got {self.torque_limit_nm}")

    def gravity_torque(self, theta: np.ndarray, out: np.ndarray) -> None:
        """τ̂_g(θ) into out (3,), scalar math: two angles do not pay for numpy's per-call overhead."""
        a2, b2, a3, b3 = self.gravity
        t2 = float(theta[1])
        t23 = t2 + float(theta[2])
        g3 = a3 * math.cos(t23) + b3 * math.sin(t23)
        out[0] = 0.0
        out[1] = a2 * math.cos(t2) + b2 * math.sin(t2) + g3
        out[2] = g3
