"""The control laws against spec-bilateral-sim §2-§4, by hand-computed cases and against the equations written out
one by one (tests/control/reference.py)."""

import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from bilateral_il.control import (
    PRESETS,
    ArmModel,
    AutonomousController,
    BilateralController,
    FourChannelLaw,
    Gains,
    ObservedJoints,
    preset,
)

from .reference import ReferenceJoints

ARM = ArmModel((2e-3, 2.3e-3, 7e-4), gravity=(-0.086, 0.01, -0.035, 0.004))


def test_presets_match_the_spec():
    assert (PRESETS["paper"].kp, PRESETS["paper"].kd, PRESETS["paper"].kf, PRESETS["paper"].g_dis) == (121, 22, 1, 40)
    s = PRESETS["sim"]
    assert (s.kp, s.kd, s.kf, s.g_pd, s.g_dis, s.g_reac) == (400, 40, 1, 100, 100, 100)
    assert s.control_period_s == 1e-3
    stiff = PRESETS["stiff"]  # the run-time deviation: omega_n 30 rad/s, critically damped, the sim's observers
    assert (stiff.kp, stiff.kd) == (30.0**2, 2 * 30.0) and (stiff.kf, stiff.g_dis) == (s.kf, s.g_dis)


def test_gains_reject_bad_values():
    with pytest.raises(ValueError, match="g_dis"):
        Gains(400, 40, 1, 100, 600, 100)  # g·T_s = 0.6: the forward-Euler filter is not safe
    with pytest.raises(ValueError, match="kf"):
        Gains(400, 40, -1, 100, 100, 100)
    with pytest.raises(ValueError, match="unknown gain preset"):
        preset("soft")


def test_four_channel_law_equal_inertias_is_spec_3_1():
    """τ_l^ref = −(J/2)[Kp e + Kd ė] − (Kf/2)(τ_l+τ_f); τ_f^ref = +(J/2)[…] − (Kf/2)(…)."""
    g = preset("sim")
    J = np.array(ARM.nominal_inertia)
    law = FourChannelLaw(g, J, J)
    th_l, th_f = np.array([0.1, 0.2, 0.3]), np.array([0.09, 0.25, 0.3])
    w_l, w_f = np.array([0.5, -0.1, 0.0]), np.array([0.4, 0.0, 0.2])
    t_l, t_f = np.array([-0.01, -0.1, 0.02]), np.array([0.012, 0.09, -0.01])
    x = np.concatenate([th_l, th_f, w_l, w_f, t_l, t_f])
    out = np.zeros(6)
    np.dot(law.bilateral(), x, out=out)
    pd = J / 2 * (g.kp * (th_l - th_f) + g.kd * (w_l - w_f))
    force = g.kf / 2 * (t_l + t_f)
    np.testing.assert_allclose(out[:3], -pd - force, rtol=1e-12)
    np.testing.assert_allclose(out[3:], pd - force, rtol=1e-12)


def test_four_channel_law_unequal_inertias_is_spec_3_2():
    g = preset("sim")
    jl, jf = np.array([1e-3, 2e-3, 3e-3]), np.array([3e-3, 1e-3, 1e-3])
    a = FourChannelLaw(g, jl, jf).bilateral()
    e, s = np.array([0.01, 0.02, -0.01]), np.array([0.1, -0.2, 0.05])
    x = np.concatenate([e, np.zeros(3), np.zeros(6), s, np.zeros(3)])  # θ_l = e, θ_f = 0, τ_l = s, τ_f = 0
    wpd = jl * jf / (jl + jf)
    np.testing.assert_allclose(a @ x, np.concatenate([-wpd * g.kp * e - jl / (jl + jf) * g.kf * s,
                                                      wpd * g.kp * e - jf / (jl + jf) * g.kf * s]), rtol=1e-12)


@pytest.mark.parametrize("mode", ["bilateral", "autonomous"])
def test_fused_tick_equals_the_equations(mode):
    """The two-matrix fused tick reproduces the spec's equations step by step, clip included."""
    g = preset("sim")
    rng = np.random.default_rng(1)
    if mode == "bilateral":
        law = FourChannelLaw(g, ARM.nominal_inertia, ARM.nominal_inertia)
        fast, ref = ObservedJoints(g, [ARM, ARM], law.bilateral()), ReferenceJoints(g, [ARM, ARM], law.bilateral())
        theta = np.array([0.0, 0.05, 1.25, 0.01, 0.06, 1.2])
    else:
        law = FourChannelLaw(g, ARM.nominal_inertia, ARM.nominal_inertia)
        on_follower, on_command = law.autonomous()
        fast, ref = ObservedJoints(g, [ARM], on_follower, on_command), ReferenceJoints(g, [ARM], on_follower, on_command)
        theta = np.array([0.0, 0.05, 1.25])
    fast.reset(theta)
    ref.reset(theta)
    clipped = False
    for k in range(300):
        theta = theta + rng.normal(0, 5e-3, theta.size)
        command = rng.normal(0, 0.3, 9) if mode == "autonomous" else None
        if command is not None:
            fast.command[:] = command
        a = fast.step(theta).copy()
        b = ref.step(theta, command)
        np.testing.assert_allclose(a, b, atol=1e-12)
        np.testing.assert_allclose(fast.tau_reac, ref.tau_reac, atol=1e-12)
        np.testing.assert_allclose(fast.omega, ref.omega, atol=1e-10)
        clipped |= bool(np.any(np.abs(a) >= ARM.torque_limit_nm - 1e-12))
    assert clipped  # the torque limit was exercised


def test_pseudo_derivative_one_step_by_hand():
    """ω_1 = (1 − g T)·0 + g·(θ_1 − θ_0) = 100 · 0.001 = 0.1 rad/s for a 1 mrad step."""
    g = preset("sim")
    obs = ObservedJoints(g, [ArmModel((1e-3,) * 3)], np.zeros((3, 9)))
    obs.reset(np.zeros(3))
    obs.step(np.array([1e-3, 0.0, 0.0]))
    assert obs.omega[0] == pytest.approx(0.1)
    obs.step(np.array([1e-3, 0.0, 0.0]))
    assert obs.omega[0] == pytest.approx(0.1 * 0.9)


def test_start_up_is_transient_free():
    """DOB starts at the gravity torque and RFOB at zero (spec §12 point 3): at rest nothing moves."""
    c = BilateralController(preset("sim"), ARM, ARM)
    theta = np.array([0.0, 0.1, 1.2, 0.0, 0.1, 1.2])
    c.reset(theta)
    g = np.zeros(3)
    ARM.gravity_torque(theta[:3], g)
    for _ in range(50):
        tau = c.step(theta)
    np.testing.assert_allclose(tau, np.concatenate([g, g]), atol=1e-12)
    np.testing.assert_allclose(c.observers.tau_reac, 0.0, atol=1e-12)


def test_autonomous_command_layout():
    """The command is interleaved j1.pos, j1.vel, j1.torque, …; a torque command alone gives −(Kf/2)τ_cmd."""
    g = preset("sim")
    c = AutonomousController(g, ArmModel((1e-3,) * 3))
    theta = np.zeros(3)
    c.reset(theta)
    c.command[:] = [0, 0, 0.02, 0, 0, 0, 0, 0, 0]
    tau = c.step(theta)
    assert tau[0] == pytest.approx(-0.5 * 0.02)
    assert tau[1] == pytest.approx(0.0) and tau[2] == pytest.approx(0.0)


def test_tick_writes_into_preallocated_buffers():
    """The tick returns the same buffer every time and retains no memory (the hot path allocates no arrays of its
    own; its speed is measured by `bil bench`)."""
    c = BilateralController(preset("sim"), ARM, ARM)
    theta = np.array([0.0, 0.1, 1.2, 0.0, 0.1, 1.2])
    c.reset(theta)
    first = c.step(theta)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    for _ in range(2000):
        assert c.step(theta) is first
    grown = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    assert grown < 1024


def test_control_does_not_import_mujoco():
    code = "import sys, bilateral_il.control; assert 'mujoco' not in sys.modules, 'control imported mujoco'"
    subprocess.run([sys.executable, "-c", code], check=True)
