"""Pearson (PE) divergence by RuLSIF on Hankel samples (spec-models §5; Yamada et al. 2011, Liu et al. 2013).

    g(Y) = Σ_l θ_l K(Y, c_l),  K(Y, c) = exp(−‖Y − c‖² / (2σ²)),  centres c_l from the numerator samples
    Ĥ = (α/n) Σ_i k(Y_i)k(Y_i)ᵀ + ((1−α)/n') Σ_j k(Y'_j)k(Y'_j)ᵀ,   ĥ = (1/n) Σ_i k(Y_i),   θ̂ = (Ĥ + λI)⁻¹ ĥ
    PÊ_α = −(α/2n) Σ_i g(Y_i)² − ((1−α)/2n') Σ_j g(Y'_j)² + (1/n) Σ_i g(Y_i) − ½

θ is not clipped (Liu's MATLAB); σ and λ by Liu's 5-fold cross-validation of the squared loss over
σ ∈ median·{0.6, 0.8, 1.0, 1.2, 1.4} and λ ∈ 10^{−3…1}. The symmetric score is PE(P‖P') + PE(P'‖P).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SIGMA_FACTORS = (0.6, 0.8, 1.0, 1.2, 1.4)
LAMBDAS = tuple(10.0 ** np.arange(-3, 2))
MAX_CENTRES = 100


def hankel(series: np.ndarray, k: int) -> np.ndarray:
    """Subsequence samples Y(t) = [y(t); …; y(t+k−1)] as columns: (d·k, T − k + 1)."""
    y = np.asarray(series, float)
    y = y[:, None] if y.ndim == 1 else y
    T = len(y)
    if T < k:
        raise ValueError(f"series of {T} samples is shorter than the window k = {k}")
    return np.stack([y[t:t + k].reshape(-1) for t in range(T - k + 1)], axis=1)


def _kernel(x: np.ndarray, c: np.ndarray, sigma: float) -> np.ndarray:
    """(n, b) Gaussian kernel values for samples x (n, D) and centres c (b, D)."""
    d2 = (x * x).sum(1)[:, None] + (c * c).sum(1)[None, :] - 2 * x @ c.T
    return np.exp(-np.maximum(d2, 0) / (2 * sigma**2))


def fit_theta(x_nu: np.ndarray, x_de: np.ndarray, centres: np.ndarray, sigma: float, lam: float, alpha: float):
    k_nu, k_de = _kernel(x_nu, centres, sigma), _kernel(x_de, centres, sigma)
    H = alpha * k_nu.T @ k_nu / len(x_nu) + (1 - alpha) * k_de.T @ k_de / len(x_de)
    h = k_nu.mean(0)
    return np.linalg.solve(H + lam * np.eye(len(centres)), h)


def pe_estimate(x_nu, x_de, centres, sigma, lam, alpha) -> float:
    """PÊ_α(P_nu ‖ P_de) for fixed σ, λ and centres (closed form, spec §5.3)."""
    theta = fit_theta(x_nu, x_de, centres, sigma, lam, alpha)
    g_nu, g_de = _kernel(x_nu, centres, sigma) @ theta, _kernel(x_de, centres, sigma) @ theta
    return float(-alpha / 2 * np.mean(g_nu**2) - (1 - alpha) / 2 * np.mean(g_de**2) + np.mean(g_nu) - 0.5)


def _median_distance(x: np.ndarray) -> float:
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    d2 = d2[d2 > 0]
    return float(np.sqrt(0.5 * np.median(d2))) if d2.size else 1.0


def rulsif_pe(x_nu: np.ndarray, x_de: np.ndarray, alpha: float = 0.01, folds: int = 5,
              rng: np.random.Generator | None = None) -> tuple[float, float, float]:
    """PÊ_α(P_nu ‖ P_de) with σ, λ from 5-fold CV; samples are rows (n, D). Returns (PE, σ, λ)."""
    rng = np.random.default_rng(0) if rng is None else rng
    x_nu, x_de = np.asarray(x_nu, float), np.asarray(x_de, float)
    centres = x_nu[rng.choice(len(x_nu), min(MAX_CENTRES, len(x_nu)), replace=False)]
    med = _median_distance(np.concatenate([x_nu, x_de])[:400])
    f_nu, f_de = rng.integers(0, folds, len(x_nu)), rng.integers(0, folds, len(x_de))
    best = (np.inf, med, 1.0)
    for s in (med * f for f in SIGMA_FACTORS):
        for lam in LAMBDAS:
            scores = []
            for f in range(folds):
                tr_nu, te_nu, tr_de, te_de = x_nu[f_nu != f], x_nu[f_nu == f], x_de[f_de != f], x_de[f_de == f]
                if min(len(tr_nu), len(te_nu), len(tr_de), len(te_de)) == 0:
                    continue
                theta = fit_theta(tr_nu, tr_de, centres, s, lam, alpha)
                g_nu, g_de = _kernel(te_nu, centres, s) @ theta, _kernel(te_de, centres, s) @ theta
                scores.append(alpha / 2 * np.mean(g_nu**2) + (1 - alpha) / 2 * np.mean(g_de**2) - np.mean(g_nu))
            if scores and np.mean(scores) < best[0]:
                best = (float(np.mean(scores)), s, lam)
    _, sigma, lam = best
    return pe_estimate(x_nu, x_de, centres, sigma, lam, alpha), sigma, lam


def symmetric_pe(a: np.ndarray, b: np.ndarray, alpha: float = 0.01, rng: np.random.Generator | None = None) -> float:
    """PE(P‖P') + PE(P'‖P) (paper eq. 9), each direction fitted on its own numerator's centres."""
    rng = np.random.default_rng(0) if rng is None else rng
    return rulsif_pe(a, b, alpha, rng=rng)[0] + rulsif_pe(b, a, alpha, rng=rng)[0]


def pe_over_time(run: np.ndarray, reference: np.ndarray, k: int = 10, n: int = 50, stride: int = 10,
                 alpha: float = 0.01, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The paper's figure (§II-F): at each time t, the symmetric PE between n Hankel samples of the autonomous run
    and of the reference (training) series, both from [t, t + n + k − 1). Per channel series (T,) or (T, d);
    both are scaled by the reference's std. Returns (times in samples, scores)."""
    run, reference = np.asarray(run, float), np.asarray(reference, float)
    scale = np.std(reference, axis=0) + 1e-12
    run, reference = run / scale, reference / scale
    T = min(len(run), len(reference))
    rng = np.random.default_rng(seed)
    times = np.arange(0, T - (n + k - 1) + 1, stride)
    scores = [symmetric_pe(hankel(run[t:t + n + k - 1], k).T, hankel(reference[t:t + n + k - 1], k).T, alpha, rng)
              for t in times]
    return times, np.array(scores)


def trial_curves(episodes, episode_index: int, trial_parquet: Path, channels: list[str], k: int = 10, n: int = 50,
                 stride: int = 10, alpha: float = 0.01, seed: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """PE divergence over time (s) of a `bil eval` trial's follower against a training episode, per channel."""
    import pyarrow.parquet as pq

    from ..data import channel_names
    from ..data.preprocess import MODEL_PERIOD_S, decimate, decimation_factor

    table = pq.read_table(trial_parquet)
    n3 = 3 * episodes[0].n_joints
    follower = np.asarray(table.column("observation.state").combine_chunks().flatten().to_numpy()).reshape(-1, n3)
    names = channel_names(episodes[0].n_joints)
    run = follower[::decimation_factor(1000.0)]  # bil eval records at the 1 kHz control rate
    ref = decimate(episodes[episode_index])[0][:, :n3]
    curves = {}
    for c in channels:
        i = names.index(c)
        t, s = pe_over_time(run[:, i], ref[:, i], k=k, n=n, stride=stride, alpha=alpha, seed=seed)
        curves[c] = (t * MODEL_PERIOD_S, s)
    return curves


def pe_figure_for_trial(episodes, episode_index: int, trial_parquet: Path, channels: list[str], out: Path,
                        **kwargs) -> dict[str, dict]:
    from .plots import pe_figure

    curves = trial_curves(episodes, episode_index, trial_parquet, channels, **kwargs)
    pe_figure(out, curves, f"PE divergence: {Path(trial_parquet).name} against training episode {episode_index}")
    return {c: {"mean": float(np.mean(s)), "max": float(np.max(s))} for c, (_, s) in curves.items()}
