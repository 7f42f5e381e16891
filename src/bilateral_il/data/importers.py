"""Importers for real robots' logs: CSV logs of bilateral rigs and the TU/e 1-DOF MAT recordings.

Both keep the real sampling rate (no resampling) and map the signals onto our convention: leader and follower
(θ, ω, τ) per joint, τ being the torque the arm exerts on its surroundings.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np

from .episode import QUANTITIES, Episode

PSEUDO_DERIVATIVE_CUTOFF_RAD_S = 100.0  # velocity from angles where a log has none (spec §2.2, sim preset)


def pseudo_derivative(theta: np.ndarray, fps: float, cutoff_rad_s: float = PSEUDO_DERIVATIVE_CUTOFF_RAD_S) -> np.ndarray:
    """ω_k = (1 − g·T)ω_{k−1} + g(θ_k − θ_{k−1}), the controller's own velocity estimate (T, joints)."""
    a = cutoff_rad_s / fps
    if not 0 < a < 1:
        raise ValueError(f"cut-off {cutoff_rad_s} rad/s is too high for {fps:g} Hz (need g/fps < 1)")
    omega = np.zeros_like(theta, dtype=float)
    for k in range(1, len(theta)):
        omega[k] = (1 - a) * omega[k - 1] + cutoff_rad_s * (theta[k] - theta[k - 1])
    return omega


def _interleave(pos: np.ndarray, vel: np.ndarray, torque: np.ndarray) -> np.ndarray:
    out = np.empty((pos.shape[0], 3 * pos.shape[1]))
    out[:, 0::3], out[:, 1::3], out[:, 2::3] = pos, vel, torque
    return out


def default_csv_columns(n_joints: int) -> dict[str, str]:
    """Our names → the CSV's: time_s, then follower_j1_pos, follower_j1_vel, follower_j1_torque, …, leader_…"""
    cols = {"time": "time_s"}
    for arm in ("follower", "leader"):
        for j in range(1, n_joints + 1):
            for q in QUANTITIES:
                cols[f"{arm}.j{j}.{q}"] = f"{arm}_j{j}_{q}"
    return cols


def import_csv(path: Path, n_joints: int = 3, column_map: dict[str, str] | None = None, task: str = "imported") -> Episode:
    """One row per tick: time, then follower and leader angle, velocity and torque per joint. `column_map` maps our
    names (time, follower.j1.pos, …) to other column names. The rate is taken from the time column."""
    path = Path(path)
    cols = default_csv_columns(n_joints) | (column_map or {})
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [c for c in cols.values() if c not in header]
        if missing:
            raise ValueError(f"{path}: missing column {missing[0]!r}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
                             + f"; expected {', '.join(list(cols.values())[:4])}, …; map other names with --column-map")
        rows = list(reader)
    if len(rows) < 2:
        raise ValueError(f"{path}: needs at least two rows, has {len(rows)}")
    data = {}
    for ours, theirs in cols.items():
        try:
            data[ours] = np.array([float(r[theirs]) for r in rows])
        except ValueError:
            bad = next(i for i, r in enumerate(rows) if not _is_float(r[theirs]))
            raise ValueError(f"{path}: column {theirs!r} row {bad + 2} is {rows[bad][theirs]!r}, expected a number") from None
        if not np.all(np.isfinite(data[ours])):
            bad = int(np.flatnonzero(~np.isfinite(data[ours]))[0])
            raise ValueError(f"{path}: column {theirs!r} row {bad + 2} is {data[ours][bad]}, expected a finite number")
    dt = np.diff(data["time"])
    fps = 1.0 / np.median(dt)
    if np.any(dt <= 0) or np.max(np.abs(dt - 1 / fps)) > 0.01 / fps:
        raise ValueError(f"{path}: column {cols['time']!r} is not evenly spaced (rate {fps:.1f} Hz ± more than 1 %)")
    arms = {arm: _interleave(*(np.stack([data[f"{arm}.j{j}.{q}"] for j in range(1, n_joints + 1)], axis=1)
                               for q in QUANTITIES)) for arm in ("follower", "leader")}
    return Episode(round(fps, 6), arms["follower"], arms["leader"], task,
                   {"source": str(path.name), "robot_type": "csv_log"})


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def import_tue_mat(path: Path) -> Episode:
    """A TU/e 1-DOF lever recording (../shared/data/tue-1dof-bilateral): 2 kHz, master = leader, slave = follower.

    Signals: positions [rad] (master, slave); interaction torques [N·m] (−F_h: hand on master, F_e: environment
    on slave). Our τ is the torque each arm exerts on its surroundings: τ_l = −F_h (the column as it is) and
    τ_f = −F_e. No velocity channel: ω by the pseudo-derivative, as the controller would.
    """
    from scipy.io import loadmat  # scipy is only needed here

    path = Path(path)
    try:
        with warnings.catch_warnings():  # the TU/e files repeat a workspace variable named "None"; harmless
            warnings.simplefilter("ignore")
            mat = loadmat(path, squeeze_me=True, struct_as_record=False)
    except Exception as e:  # noqa: BLE001 (scipy raises many types for bad files)
        raise ValueError(f"{path}: not a readable MAT file ({e})") from None
    try:
        ts = float(mat["Ts"])
        signals = mat["scope"].signals
        pos, torque = np.asarray(signals[0].values, float), np.asarray(signals[1].values, float)
    except (KeyError, AttributeError, IndexError) as e:
        raise ValueError(f"{path}: expected Ts and scope.signals[0..1] (positions, interaction torques): {e}") from None
    if pos.shape != torque.shape or pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"{path}: positions {pos.shape} and torques {torque.shape} must both be (N, 2)")
    for name, x in (("positions", pos), ("torques", torque)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{path}: {name} hold non-finite values")
    fps = 1.0 / ts
    theta_l, theta_f = pos[:, :1], pos[:, 1:]
    tau_l, tau_f = torque[:, :1], -torque[:, 1:]
    leader = _interleave(theta_l, pseudo_derivative(theta_l, fps), tau_l)
    follower = _interleave(theta_f, pseudo_derivative(theta_f, fps), tau_f)
    meta = {"source": path.name, "robot_type": "tue_1dof_lever", "lever_inertia_kgm2": float(mat.get("J", np.nan)),
            "velocity": f"pseudo-derivative, {PSEUDO_DERIVATIVE_CUTOFF_RAD_S:g} rad/s"}
    return Episode(fps, follower, leader, f"lever teleoperation ({path.stem.replace('question1a_', '')})", meta)


IMPORTERS = {".csv": import_csv, ".mat": import_tue_mat}


def import_file(path: Path, **kwargs) -> Episode:
    suffix = Path(path).suffix.lower()
    if suffix not in IMPORTERS:
        raise ValueError(f"{path}: unknown format {suffix!r}; expected one of {', '.join(IMPORTERS)}")
    if not Path(path).exists():
        raise ValueError(f"{path}: no such file")
    return IMPORTERS[suffix](path, **kwargs) if suffix == ".csv" else IMPORTERS[suffix](path)
