"""Per-joint sensing, observers and torque law, fused into two matrix products per 1 ms tick.

The equations (spec-bilateral-sim §2.2-§2.3), per joint, in the order of one tick:

    ω_k     = (1 − g_pd·T_s)·ω_{k−1} + g_pd·(θ_k − θ_{k−1})             pseudo-derivative (forward Euler)
    τ^ref   = K_x·[θ_k; ω_k; τ̂_{k−1}] + K_c·c_k                          a linear law (4ch, autonomous)
    τ^m     = clip(τ^ref + τ̂^dis_{k−1}, ±τ_max)
    y^dis  += g_dis·T_s·(τ^m + g_dis·J_n·ω_k − y^dis);   τ̂^dis = y^dis − g_dis·J_n·ω_k            DOB
    y^reac += g_reac·T_s·(τ^m + g_reac·J_n·ω_k − τ̂_g(θ_k) − τ̂_fric(ω_k) − y^reac);
                                                         τ̂ = y^reac − g_reac·J_n·ω_k              RFOB
    τ̂_fric(ω) = D·ω + F_c·tanh(ω/ε)

Everything but the clip, the Coulomb tanh and the gravity model is linear, so the state lives in one buffer S and
a tick is: stage 1, [ω_k; τ^m_raw] = P·S; clip; the nonlinear terms; stage 2, [y^dis; y^reac; τ̂^dis; τ̂] = Q·S.
Python's per-call overhead, not arithmetic, sets the cost of a 6-joint tick, so fewer, larger numpy calls win
(spec §12 point 10). tests/control/test_observers.py checks this against the equations written out one by one.
"""

from __future__ import annotations

import numpy as np

from .arm_model import ArmModel
from .gains import Gains

# layout of the state buffer S, in blocks of n (the command block c has its own length): θ, ω, τ̂ first, so that
# S[:3n] is the (3, n) state a law and a recorder read; stage 2 writes the contiguous blocks _STAGE2 in one copy
_BLOCKS = ("theta", "omega", "tau_reac", "tau_dis", "lpf_dis", "lpf_reac", "theta_prev", "tau_motor", "nonlinear")
_STAGE2 = ("tau_reac", "tau_dis", "lpf_dis", "lpf_reac")


class ObservedJoints:
    """n = 3·len(arms) joints under a linear torque law, with the state buffer S laid out as _BLOCKS + command.

    `theta`, `omega`, `tau_reac` (the RFOB's τ̂), `tau_dis`, `tau_motor` and `command` are views into S, and
    `state` is the (3, n) view [θ; ω; τ̂].
    """

    def __init__(self, gains: Gains, arms: list[ArmModel], law_state: np.ndarray, law_command: np.ndarray | None = None):
        n = 3 * len(arms)
        nc = 0 if law_command is None else law_command.shape[1]
        if law_state.shape != (n, 3 * n):
            raise ValueError(f"law_state must be ({n}, {3 * n}) for [θ; ω; τ̂], got {law_state.shape}")
        self.arms, self.n = arms, n
        ts = gains.control_period_s
        per_joint = lambda attr: np.repeat([getattr(a, attr) for a in arms], 3)  # noqa: E731
        self.nominal_inertia = np.concatenate([a.nominal_inertia for a in arms])  # J_n [kg·m²]
        self.torque_limit = per_joint("torque_limit_nm")
        self._neg_limit = -self.torque_limit
        self._coulomb = per_joint("coulomb_nm")
        self._inv_eps = 1.0 / per_joint("coulomb_smoothing_rad_s")

        self.S = np.zeros(len(_BLOCKS) * n + nc)
        at = {name: slice(i * n, (i + 1) * n) for i, name in enumerate(_BLOCKS)}
        c = slice(len(_BLOCKS) * n, len(_BLOCKS) * n + nc)
        for name, s in at.items():
            setattr(self, name, self.S[s])
        self.command = self.S[c]
        self.state = self.S[:3 * n].reshape(3, n)
        self._obs_out = self.S[at[_STAGE2[0]].start:at[_STAGE2[-1]].stop]

        I, Z = np.eye(n), np.zeros((n, n))  # noqa: E741
        a_pd = gains.g_pd * ts
        # stage 1: ω_k = (1 − a_pd)·ω + g_pd·(θ − θ_prev); τ^m_raw = K_θ·θ + K_ω·ω_k + K_τ·τ̂ + τ̂^dis + K_c·c
        P = np.zeros((2 * n, self.S.size))
        P[:n, at["theta"]] = gains.g_pd * I
        P[:n, at["theta_prev"]] = -gains.g_pd * I
        P[:n, at["omega"]] = (1 - a_pd) * I
        k_theta, k_omega, k_tau = law_state[:, :n], law_state[:, n:2 * n], law_state[:, 2 * n:]
        P[n:] = k_omega @ P[:n]
        P[n:, at["theta"]] += k_theta
        P[n:, at["tau_reac"]] += k_tau
        P[n:, at["tau_dis"]] += I
        if nc:
            P[n:, c] = law_command
        # stage 2 (ω already updated in S): filters and outputs, rows in the order of _STAGE2
        rows = {}
        D = np.diag(per_joint("viscous"))
        for g, lpf, output, extra in ((gains.g_dis, "lpf_dis", "tau_dis", None),
                                      (gains.g_reac, "lpf_reac", "tau_reac", "nonlinear")):
            a, gj = g * ts, np.diag(g * self.nominal_inertia)
            new = np.zeros((n, self.S.size))  # y' = (1 − a)·y + a·(τ^m + g·J_n·ω − [D·ω + nonlinear])
            new[:, at[lpf]] = (1 - a) * I
            new[:, at["tau_motor"]] = a * I
            new[:, at["omega"]] = a * (gj - (D if extra else Z))
            if extra:
                new[:, at[extra]] = -a * I
            out = new.copy()  # τ̂ = y' − g·J_n·ω
            out[:, at["omega"]] -= gj
            rows[lpf], rows[output] = new, out
        self._P, self._Q = P, np.vstack([rows[b] for b in _STAGE2])
        self._stage1, self._stage2 = np.zeros(2 * n), np.zeros(4 * n)  # np.dot's out must not alias its input
        self._gravity = np.zeros(n)
        self._gravity_views = [(a, self.theta[3 * i:3 * i + 3], self._gravity[3 * i:3 * i + 3]) for i, a in enumerate(arms)]

    def reset(self, theta: np.ndarray) -> None:
        """Start at rest: ω = 0, DOB output = gravity torque, RFOB output = 0 (spec §12 point 3)."""
        self.S[:len(_BLOCKS) * self.n] = 0.0
        self.theta[:] = theta
        self.theta_prev[:] = theta
        self._update_gravity()
        self.lpf_dis[:] = self._gravity  # τ̂^dis = y^dis − g·J_n·ω = τ_g at ω = 0
        self.tau_dis[:] = self._gravity
        self.tau_motor[:] = self._gravity

    def _update_gravity(self) -> None:
        for arm, theta, out in self._gravity_views:
            arm.gravity_torque(theta, out)

    def step(self, theta: np.ndarray) -> np.ndarray:
        """One tick from the measured angles θ (n,); returns τ^m (n,). Write `command` before calling."""
        self.theta[:] = theta
        np.dot(self._P, self.S, out=self._stage1)
        self.omega[:] = self._stage1[:self.n]
        np.minimum(self._stage1[self.n:], self.torque_limit, out=self.tau_motor)
        np.maximum(self.tau_motor, self._neg_limit, out=self.tau_motor)
        self.theta_prev[:] = theta
        # nonlinear RFOB inputs: τ̂_g(θ) + F_c·tanh(ω/ε) (the viscous D·ω is in Q)
        self._update_gravity()
        nl = self.nonlinear
        np.multiply(self.omega, self._inv_eps, out=nl)
        np.tanh(nl, out=nl)
        nl *= self._coulomb
        nl += self._gravity
        np.dot(self._Q, self.S, out=self._stage2)
        self._obs_out[:] = self._stage2
        return self.tau_motor
