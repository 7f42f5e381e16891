"""Curve distances for judging ink against template strokes: Hausdorff (after the best translation and size) and
the discrete Fréchet distance (spec-bilateral-sim §8.1 point 4)."""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class Fit:
    """How ink is laid onto its template: scaled by 1 / size about its centroid, then shifted by offset [m]. size is
    the ink's size against the template's (1.1: drawn 10 % large)."""
    offset: np.ndarray
    size: float
    centroid: np.ndarray
    distance: float = float("nan")
    """Hausdorff(apply(ink), template) [m]."""

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.centroid + (points - self.centroid) / self.size + self.offset


def best_fit(ink: np.ndarray, template: np.ndarray) -> Fit:
    """The translation and size that minimise the Hausdorff distance of ink (N, 2) to template (M, 2).

    Starts from the centroid difference at size 1 and refines with Nelder-Mead (the objective is not smooth)."""
    tree = cKDTree(template)
    c = ink.mean(0)
    x0 = np.array([*(template.mean(0) - c), 0.0])  # offset, log size
    simplex = x0 + np.array([[0, 0, 0], [2e-3, 0, 0], [0, 2e-3, 0], [0, 0, 0.05]])  # 2 mm, 5 % of size
    res = minimize(lambda x: hausdorff(Fit(x[:2], np.exp(x[2]), c).apply(ink), template, tree), x0,
                   method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-6, "initial_simplex": simplex})
    return Fit(np.asarray(res.x[:2]), float(np.exp(res.x[2])), c, float(res.fun))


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
