"""The observer and law equations of spec-bilateral-sim §2-§3 written out one by one, as the test oracle for the
fused implementation in bilateral_il.control."""

import numpy as np


class ReferenceJoints:
    def __init__(self, gains, arms, law_state, law_command=None):
        self.g, self.arms, self.K, self.Kc = gains, arms, law_state, law_command
        self.J = np.concatenate([a.nominal_inertia for a in arms])
        self.lim = np.repeat([a.torque_limit_nm for a in arms], 3)
        self.D = np.repeat([a.viscous for a in arms], 3)
        self.Fc = np.repeat([a.coulomb_nm for a in arms], 3)
        self.eps = np.repeat([a.coulomb_smoothing_rad_s for a in arms], 3)

    def gravity(self, theta):
        out = np.zeros_like(theta)
        for i, a in enumerate(self.arms):
            a.gravity_torque(theta[3 * i:3 * i + 3], out[3 * i:3 * i + 3])
        return out

    def reset(self, theta):
        self.theta = np.array(theta, float)
        self.omega = np.zeros_like(self.theta)
        self.y_dis = self.gravity(self.theta)
        self.y_reac = np.zeros_like(self.theta)
        self.tau_dis = self.y_dis.copy()
        self.tau_reac = np.zeros_like(self.theta)

    def step(self, theta, command=None):
        g, ts = self.g, self.g.control_period_s
        theta = np.asarray(theta, float)
        self.omega = self.omega + g.g_pd * ts * ((theta - self.theta) / ts - self.omega)
        self.theta = theta
        tau_ref = self.K @ np.concatenate([self.theta, self.omega, self.tau_reac])
        if self.Kc is not None:
            tau_ref = tau_ref + self.Kc @ command
        tau_m = np.clip(tau_ref + self.tau_dis, -self.lim, self.lim)
        u_dis = tau_m + g.g_dis * self.J * self.omega
        self.y_dis = self.y_dis + g.g_dis * ts * (u_dis - self.y_dis)
        self.tau_dis = self.y_dis - g.g_dis * self.J * self.omega
        fric = self.D * self.omega + self.Fc * np.tanh(self.omega / self.eps)
        u_reac = tau_m + g.g_reac * self.J * self.omega - self.gravity(self.theta) - fric
        self.y_reac = self.y_reac + g.g_reac * ts * (u_reac - self.y_reac)
        self.tau_reac = self.y_reac - g.g_reac * self.J * self.omega
        return tau_m
