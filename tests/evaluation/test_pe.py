"""RuLSIF / PE divergence against the closed form, against densratio (exact version pinned in the test extra), and
its behaviour on shifted distributions (spec-models §5.9)."""

import numpy as np
import pytest

from bilateral_il.evaluation.pe import _kernel, fit_theta, hankel, pe_estimate, pe_over_time, symmetric_pe


def test_hankel_shape_and_columns():
    y = np.arange(20, dtype=float).reshape(10, 2)
    H = hankel(y, 3)
    assert H.shape == (6, 8)
    np.testing.assert_array_equal(H[:, 2], np.concatenate([y[2], y[3], y[4]]))


def test_closed_form_by_hand():
    """One centre: θ = h / (H + λ), the PE formula evaluated by hand."""
    x_nu, x_de, c = np.array([[0.0], [1.0]]), np.array([[2.0], [3.0]]), np.array([[0.0]])
    sigma, lam, alpha = 1.0, 0.1, 0.5
    k_nu, k_de = np.exp(-np.array([0.0, 1.0]) / 2), np.exp(-np.array([4.0, 9.0]) / 2)
    H = alpha * np.mean(k_nu**2) + (1 - alpha) * np.mean(k_de**2)
    theta = np.mean(k_nu) / (H + lam)
    g_nu, g_de = theta * k_nu, theta * k_de
    pe = -alpha / 2 * np.mean(g_nu**2) - (1 - alpha) / 2 * np.mean(g_de**2) + np.mean(g_nu) - 0.5
    assert fit_theta(x_nu, x_de, c, sigma, lam, alpha)[0] == pytest.approx(theta)
    assert pe_estimate(x_nu, x_de, c, sigma, lam, alpha) == pytest.approx(pe)


def test_same_distribution_near_zero_and_shift_grows():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(200, 2))
    same = symmetric_pe(base, rng.normal(size=(200, 2)))
    scores = [symmetric_pe(base, rng.normal(size=(200, 2)) + [s, 0]) for s in (0.5, 1.0, 2.0)]
    assert abs(same) < 0.05
    assert scores[0] > same and scores[0] < scores[1] < scores[2]


def test_agrees_with_densratio_for_fixed_sigma_lambda_and_centres():
    densratio = pytest.importorskip("densratio", reason="the densratio cross-check needs the test extra")
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(100, 2)), rng.normal(size=(120, 2)) + 0.5
    sigma, lam, alpha = 0.8, 0.1, 0.1
    np.random.seed(0)  # densratio draws its centres with numpy's global generator
    r = densratio.densratio(x, y, method="RuLSIF", alpha=alpha, sigma_range=[sigma], lambda_range=[lam],
                            kernel_num=len(x), verbose=False)
    centres = r.kernel_info.centers
    ours = fit_theta(x, y, centres, sigma, lam, alpha)
    theirs = np.asarray(r.theta).ravel()
    np.testing.assert_allclose(np.maximum(ours, 0), theirs, atol=1e-6)  # densratio clips θ < 0 to 0
    g = _kernel(x, centres, sigma) @ np.maximum(ours, 0)
    np.testing.assert_allclose(g, r.compute_density_ratio(x), atol=1e-6)


def test_pe_over_time_flags_a_late_change():
    rng = np.random.default_rng(2)
    ref = np.sin(np.linspace(0, 20, 400)) + 0.05 * rng.normal(size=400)
    run = ref.copy()
    run[250:] += 1.5
    t, s = pe_over_time(run, ref, k=5, n=30, stride=40)
    assert s[t + 35 < 250].max() < s[t >= 250].min()
