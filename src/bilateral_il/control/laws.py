"""The 4-channel bilateral law and the autonomous follower law (spec-bilateral-sim §3-§4).

    τ_l^ref = −W_pd·[K_p(θ_l − θ_f) + K_d(ω_l − ω_f)] − W_l·K_f·(τ_l + τ_f)
    τ_f^ref = +W_pd·[K_p(θ_l − θ_f) + K_d(ω_l − ω_f)] − W_f·K_f·(τ_l + τ_f)

with W_pd = J_l·J_f/(J_l + J_f), W_l = J_l/(J_l + J_f), W_f = J_f/(J_l + J_f) (§3.2); equal inertias give
J_n/2 and 1/2 (§3.1). In autonomous operation the model's predicted leader state (θ̂_l, ω̂_l, τ̂_l) takes the
measured leader's place in the follower's line (§4.2); the predicted velocity goes into the D-term as it is.
"""

from __future__ import annotations

import numpy as np

from .arm_model import ArmModel
from .gains import Gains
from .observers import ObservedJoints


class FourChannelLaw:
    """Position PD on the difference, force P on the sum, as gain matrices on [θ_l; θ_f; ω_l; ω_f; τ_l; τ_f]."""

    def __init__(self, gains: Gains, leader_inertia: np.ndarray, follower_inertia: np.ndarray):
        jl, jf = np.asarray(leader_inertia, float), np.asarray(follower_inertia, float)
        w_pd, w_l, w_f = jl * jf / (jl + jf), jl / (jl + jf), jf / (jl + jf)
        d = np.diag
        kp, kd, kf = d(gains.kp * w_pd), d(gains.kd * w_pd), gains.kf
        #                          θ_l  θ_f  ω_l  ω_f   τ_l           τ_f
        self.leader = np.hstack([-kp, kp, -kd, kd, -kf * d(w_l), -kf * d(w_l)])
        self.follower = np.hstack([kp, -kp, kd, -kd, -kf * d(w_f), -kf * d(w_f)])

    def bilateral(self) -> np.ndarray:
        """[τ_l^ref; τ_f^ref] = A·[θ; ω; τ̂] with θ = [θ_l; θ_f] etc. (2n, 6n)."""
        return np.vstack([self.leader, self.follower])

    def autonomous(self) -> tuple[np.ndarray, np.ndarray]:
        """τ_f^ref = A_f·[θ_f; ω_f; τ_f] + A_c·command, command interleaved (θ1, ω1, τ1, θ2, …) (§4.2)."""
        n = self.follower.shape[0]
        blocks = [self.follower[:, k * n:(k + 1) * n] for k in range(6)]  # θ_l θ_f ω_l ω_f τ_l τ_f
        on_follower = np.hstack([blocks[1], blocks[3], blocks[5]])
        on_command = np.zeros((n, 3 * n))
        for k, block in enumerate((blocks[0], blocks[2], blocks[4])):  # pos, vel, torque of the command
            on_command[:, k::3] = block
        return on_follower, on_command


class BilateralController:
    """4ch bilateral control of a leader and a follower; joint vectors are stacked [leader j1..j3, follower j1..j3]."""

    def __init__(self, gains: Gains, leader: ArmModel, follower: ArmModel):
        self.gains = gains
        self.law = FourChannelLaw(gains, leader.nominal_inertia, follower.nominal_inertia)
        self.observers = ObservedJoints(gains, [leader, follower], self.law.bilateral())

    def reset(self, theta: np.ndarray) -> None:
        self.observers.reset(theta)

    def step(self, theta: np.ndarray) -> np.ndarray:
        """One 1 ms tick: sense θ (6,), form τ^ref from this ω and last tick's τ̂, return τ^m (6,)."""
        return self.observers.step(theta)


class AutonomousController:
    """The follower alone under the 4ch law, commanded by a predicted leader state (spec §4.2).

    `command` is (θ1, ω1, τ1, θ2, ω2, τ2, θ3, ω3, τ3), the `j1.pos, j1.vel, j1.torque, …` order of the data;
    write it in place (controller.command[:] = …) at the model period and it is held until the next write.
    """

    def __init__(self, gains: Gains, follower: ArmModel, leader_inertia: tuple[float, ...] | None = None):
        self.gains = gains
        jl = follower.nominal_inertia if leader_inertia is None else leader_inertia
        self.law = FourChannelLaw(gains, jl, follower.nominal_inertia)
        self.observers = ObservedJoints(gains, [follower], *self.law.autonomous())
        self.command = self.observers.command

    def reset(self, theta: np.ndarray) -> None:
        self.observers.reset(theta)
        self.command[0::3] = theta
        self.command[1::3] = 0.0
        self.command[2::3] = 0.0

    def step(self, theta: np.ndarray) -> np.ndarray:
        return self.observers.step(theta)


class GravityCompensation:
    """Direct teaching: the follower's motors only carry the arm's weight and friction (τ^m = τ̂_g(θ) + τ̂_fric(ω)),
    so a hand on the tool moves it freely. No DOB: it would resist the hand as a disturbance."""

    def __init__(self, gains: Gains, arm: ArmModel):
        self.gains, self.arm = gains, arm
        self.theta, self.omega, self.tau_motor = np.zeros(3), np.zeros(3), np.zeros(3)
        self._prev, self._g = np.zeros(3), np.zeros(3)
        self._a = gains.g_pd * gains.control_period_s
        zero_law = np.zeros((3, 9))
        self.observers = ObservedJoints(gains, [arm], zero_law)  # the state views a recorder reads

    def reset(self, theta: np.ndarray) -> None:
        self.observers.reset(theta)
        self.theta[:] = self._prev[:] = theta
        self.omega[:] = 0.0

    def step(self, theta: np.ndarray) -> np.ndarray:
        self.omega *= 1.0 - self._a  # pseudo-derivative, as everywhere
        self.omega += self.gains.g_pd * (theta - self._prev)
        self._prev[:] = theta
        self.theta[:] = theta
        a = self.arm
        self.arm.gravity_torque(theta, self._g)
        np.clip(self._g + a.viscous * self.omega + a.coulomb_nm * np.tanh(self.omega / a.coulomb_smoothing_rad_s),
                -a.torque_limit_nm, a.torque_limit_nm, out=self.tau_motor)
        obs = self.observers  # log θ, ω; τ̂ stays 0 (no observer runs in direct teaching)
        obs.theta[:], obs.omega[:] = self.theta, self.omega
        return self.tau_motor
