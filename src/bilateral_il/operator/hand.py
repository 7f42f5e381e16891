"""The scripted human: a Cartesian impedance hand on the leader's stylus, following a plan (spec §7.1-§7.2).

    F_h = K_h·(p_ref − p) + B_h·(v_ref − v) − F_press·n̂        (K_h, B_h split into tangential and normal parts)

The hand feels the follower's contact only through the leader: while descending it takes contact as felt when
the resistance along the normal, −n̂·F_h, exceeds `contact_felt_n`; the felt surface height then anchors the rest
of the plan. Each segment's reference is computed once when the segment starts, so a tick costs a few numpy calls.
"""

from __future__ import annotations

import numpy as np

from .plan import PHASES, OperatorConfig, Segment, SurfaceFrame
from .style import OperatorStyle

_RAMP_S = 0.1  # the descent's speed ramps up over this time, so it starts without a force step


def min_jerk(n: int) -> np.ndarray:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ sampled at n ticks, τ from 1/n to 1 (the first tick moves)."""
    tau = np.arange(1, n + 1) / n
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


class ScriptedOperator:
    """Executes a plan on the leader; implements the rig's Hand hook. `phase` and `stroke` label each tick."""

    def __init__(self, plan: list[Segment], frame: SurfaceFrame, leader_offset_m: np.ndarray,
                 cfg: OperatorConfig = OperatorConfig(), style: OperatorStyle = OperatorStyle(),
                 rng: np.random.Generator | None = None, dt_s: float = 1e-3):
        self.plan, self.frame, self.cfg, self.dt = plan, frame, cfg, dt_s
        self._offset = np.asarray(leader_offset_m, float)
        n = frame.normal
        t_proj = np.eye(3) - np.outer(n, n)
        self._K = cfg.k_tangential_n_per_m * t_proj + cfg.k_normal_n_per_m * np.outer(n, n)
        self._B = cfg.b_tangential_ns_per_m * t_proj + cfg.b_normal_ns_per_m * np.outer(n, n)
        self.max_steps = int(round(sum(s.duration_s for s in plan) / dt_s)) + 1
        noise = style.hand_noise(rng, self.max_steps + 1, dt_s)
        self._noise_force = None if noise is None else (noise @ frame.basis[:2]) @ self._K.T
        self._a, self._b = np.zeros(3), np.zeros(3)
        first = next((s.pieces[0][0] for s in plan if s.kind == "stroke"), np.zeros(2))
        self.start_uvw = np.array([first[0], first[1], cfg.hover_w_m])
        self.reset()

    def reset(self) -> None:
        self.surface_w: float | None = None  # felt surface height along the normal [m]
        self.done = False
        self.phase, self.stroke = PHASES["hold"], -1
        self._seg_index, self._t = -1, 0
        self._uvw = self.start_uvw[None].copy()
        self._press = np.zeros(1)
        self._k, self._len = 0, 0
        self._descending = False

    @property
    def start_position_m(self) -> np.ndarray:
        """Where the leader's and follower's tips start: hover height above the first stroke."""
        return self.frame.to_world(self.start_uvw)

    # -- per tick ----------------------------------------------------------------------------------------------
    def force(self, rig, out: np.ndarray) -> None:
        if self._k >= self._len and not self.done:
            self._next_segment(rig)
        k = 0 if self.done else self._k
        np.dot(self._K, rig.hand_tip_pos, out=self._a)
        np.dot(self._B, rig.hand_tip_vel, out=self._b)
        np.subtract(self._ff[k], self._a, out=out)
        out -= self._b
        if self._noise_force is not None:
            out += self._noise_force[min(self._t, len(self._noise_force) - 1)]
        if self._descending and -float(out @ self.frame.normal) > self.cfg.contact_felt_n:
            tip = rig.hand_tip_pos - self._offset
            self.surface_w = float(self.frame.to_surface(tip)[2])
            self._len = k + 1  # contact felt: this segment ends now
        self._k += 1
        self._t += 1

    # -- per segment -------------------------------------------------------------------------------------------
    def _next_segment(self, rig) -> None:
        uvw0, press0 = self._uvw[min(self._k, len(self._uvw)) - 1], self._press[min(self._k, len(self._press)) - 1]
        if self._descending and self.surface_w is None:
            raise RuntimeError(f"the operator felt no contact within "
                               f"{self.cfg.max_descend_s * self.cfg.descend_speed_m_s * 1e3:.0f} mm of descent: "
                               "the surface is out of reach")
        self._seg_index += 1
        if self._seg_index >= len(self.plan):  # plan finished: hold the last reference
            self.done = True
            self._ff = self._ff[-1:]
            return
        seg = self.plan[self._seg_index]
        steps = max(1, int(round(seg.duration_s / self.dt)))
        uvw, press = self._realise(seg, steps, np.asarray(uvw0, float), float(press0))
        self._uvw, self._press = uvw, press
        p = self.frame.to_world(uvw) + self._offset
        v = np.gradient(p, self.dt, axis=0) if len(p) > 1 else np.zeros_like(p)
        self._ff = p @ self._K.T + v @ self._B.T - press[:, None] * self.frame.normal
        self._k, self._len = 0, len(uvw)
        self._descending = seg.kind == "descend"
        self.phase, self.stroke = PHASES[seg.kind], seg.stroke

    def _realise(self, seg: Segment, steps: int, uvw0: np.ndarray, press0: float) -> tuple[np.ndarray, np.ndarray]:
        """The segment's reference (steps, 3) in (u, v, w) and its press force (steps,)."""
        cfg, s = self.cfg, min_jerk(steps)
        uvw = np.repeat(uvw0[None], steps, axis=0)
        press = np.full(steps, press0)
        if seg.kind == "descend":
            t = np.arange(1, steps + 1) * self.dt  # speed ramps linearly to its constant value over _RAMP_S
            speed = cfg.descend_speed_m_s if seg.speed_m_s is None else seg.speed_m_s
            travelled = speed * np.where(t < _RAMP_S, t**2 / (2 * _RAMP_S), t - _RAMP_S / 2)
            uvw[:, 2] = uvw0[2] - travelled
            press[:] = 0.0
            return uvw, press
        surface = self.surface_w
        if seg.kind in ("press", "stroke", "release"):
            target_w = surface - cfg.overshoot_m
        elif seg.kind in ("lift", "transit"):
            target_w = surface + seg.w
        else:  # hold
            target_w = uvw0[2] if seg.w is None else seg.w
        uvw[:, 2] = uvw0[2] + (target_w - uvw0[2]) * s
        if seg.kind == "press":
            press[:] = seg.press_n * s
        elif seg.kind == "release":
            press[:] = press0 * (1 - s)
        elif seg.kind == "stroke":
            press[:] = seg.press_n
            uvw[:, :2] = self._along(seg.pieces, steps)
        elif seg.kind == "transit":
            target = seg.pieces[0][0]
            uvw[:, :2] = uvw0[:2] + (target - uvw0[:2]) * s[:, None]
        return uvw, press

    def _along(self, pieces: list[np.ndarray], steps: int) -> np.ndarray:
        """(steps, 2) samples along the pieces, each piece min-jerk in arc length, time shared by length."""
        lengths = np.array([max(np.linalg.norm(np.diff(p, axis=0), axis=1).sum(), 1e-9) for p in pieces])
        counts = np.maximum(1, np.round(steps * lengths / lengths.sum()).astype(int))
        counts[-1] = max(1, steps - counts[:-1].sum())
        out = []
        for piece, n in zip(pieces, counts):
            seg_len = np.linalg.norm(np.diff(piece, axis=0), axis=1)
            arc = np.concatenate([[0.0], np.cumsum(seg_len)])
            target = min_jerk(n) * arc[-1]
            out.append(np.stack([np.interp(target, arc, piece[:, 0]), np.interp(target, arc, piece[:, 1])], axis=1))
        uv = np.concatenate(out)
        return uv[:steps] if len(uv) >= steps else np.concatenate([uv, np.repeat(uv[-1:], steps - len(uv), axis=0)])
