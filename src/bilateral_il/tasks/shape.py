"""Curve distances for judging ink against template strokes: Hausdorff (after the best translation) and the
discrete Fréchet distance (spec-bilateral-sim §8.1 point 4)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree


def resample(path: np.ndarray, step_m: float) -> np.ndarray:
    """Points every step_m along a polyline (N, 2), ends included."""
    d = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(d)])
    if arc[-1] <= 0:
        return path[:1].copy()
    s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / step_m)) + 1))
    return np.stack([np.interp(s, arc, path[:, k]) for k in range(path.shape[1])], axis=1)


def gate(path: np.ndarray, min_step_m: float) -> np.ndarray:
    """The points of a path at least min_step_m from the previously kept one (the first is always kept)."""
    kept = [path[0]]
    for p in path[1:]:
        if np.linalg.norm(p - kept[-1]) >= min_step_m:
            kept.append(p)
    return np.asarray(kept)


def hausdorff(a: np.ndarray, b: np.ndarray, tree_b: cKDTree | None = None) -> float:
    """Symmetric Hausdorff distance between two point sets (N, 2), (M, 2)."""
    tree_b = cKDTree(b) if tree_b is None else tree_b
    return float(max(tree_b.query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def best_translation(ink: np.ndarray, template: np.ndarray) -> tuple[np.ndarray, float]:
    """The translation d minimising Hausdorff(ink + d, template), and that distance.

    Starts from the centroid difference and refines with Nelder-Mead (the objective is not smooth)."""
    tree = cKDTree(template)
    d0 = template.mean(0) - ink.mean(0)
    res = minimize(lambda d: hausdorff(ink + d, template, tree), d0, method="Nelder-Mead",
                   options={"xatol": 1e-5, "fatol": 1e-6, "initial_simplex": d0 + np.array([[0, 0], [2e-3, 0], [0, 2e-3]])})
    return np.asarray(res.x), float(res.fun)


def frechet(a: np.ndarray, b: np.ndarray) -> float:
    """Discrete Fréchet distance (Eiter & Mannila 1994) between polylines (N, 2) and (M, 2)."""
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    n, m = d.shape
    ca = np.empty((n, m))
    ca[0] = np.maximum.accumulate(d[0])
    for i in range(1, n):
        ca[i, 0] = max(ca[i - 1, 0], d[i, 0])
        row, prev = ca[i], ca[i - 1]
        for j in range(1, m):
            row[j] = max(d[i, j], min(prev[j], prev[j - 1], row[j - 1]))
    return float(ca[-1, -1])
