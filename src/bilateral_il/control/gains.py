"""Controller gains of the 4ch bilateral law and its observers (spec-bilateral-sim §5.1)."""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Gains:
    """Acceleration-domain gains; torque = nominal inertia x acceleration."""

    kp: float
    """K_p, position gain on θ_l − θ_f [s⁻²]."""
    kd: float
    """K_d, velocity gain on ω_l − ω_f [s⁻¹]."""
    kf: float
    """K_f, force gain on τ_l + τ_f [-]."""
    g_pd: float
    """g_pd, pseudo-derivative cut-off [rad/s]."""
    g_dis: float
    """g_dis, disturbance observer cut-off [rad/s]."""
    g_reac: float
    """g_reac, reaction force observer cut-off [rad/s]."""
    control_period_s: float = 1e-3
    """T_s, control period [s]; the seed paper's 1 ms."""

    def __post_init__(self):
        for name in ("kp", "kd", "g_pd", "g_dis", "g_reac", "control_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"gain {name} must be > 0, got {getattr(self, name)}")
        if self.kf < 0:
            raise ValueError(f"gain kf must be >= 0, got {self.kf}")
        for name in ("g_pd", "g_dis", "g_reac"):
            # the forward-Euler low-pass y += g·T_s·(u − y) is stable and monotone only for g·T_s < 1 (spec §2.3)
            if getattr(self, name) * self.control_period_s >= 0.5:
                raise ValueError(f"cut-off {name}={getattr(self, name)} rad/s is too high for T_s={self.control_period_s} s "
                                 f"(need {name}·T_s < 0.5)")

    def with_(self, **changes) -> "Gains":
        return replace(self, **changes)


PRESETS: dict[str, Gains] = {
    # The lab's Touch values (spec §5.1 [R]): ω_n = 11 rad/s, ζ = 1; soft for cm-scale writing in the sim.
    "paper": Gains(kp=121.0, kd=22.0, kf=1.0, g_pd=40.0, g_dis=40.0, g_reac=40.0),
    # The sim default (spec §5.1): ω_n = 20 rad/s, ζ = 1; 0.7 mm ink error on a 2 cm circle in the prototype.
    "sim": Gains(kp=400.0, kd=40.0, kf=1.0, g_pd=100.0, g_dis=100.0, g_reac=100.0),
    # Deviation, for autonomous operation (`bil eval --gains stiff`): ω_n = 30 rad/s, ζ = 1, so the follower keeps
    # closer to the commanded path. Not for recording: the scripted operator is tuned to the sim preset's feel.
    "stiff": Gains(kp=900.0, kd=60.0, kf=1.0, g_pd=100.0, g_dis=100.0, g_reac=100.0),
}


def preset(name: str) -> Gains:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown gain preset {name!r}: expected one of {', '.join(PRESETS)}") from None
