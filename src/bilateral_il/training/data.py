"""From decimated, normalised sequences to a model's tensors: inputs, targets, validity and goals."""

from __future__ import annotations

import numpy as np
import torch

from ..data.preprocess import MODEL_PERIOD_S
from ..models import GoalSpec, Scheme
from ..sim.kinematics import forward, inverse, jacobian


def goal_sequence(s: np.ndarray, goal: GoalSpec, n_joints: int) -> np.ndarray:
    """(T, G): at step t the goal is read at the last refresh t_r = period·⌊t/period⌋, clamped at the end:
    Proposed I: F(t_r + 20); Proposed II: θ_f(t_r + 10), θ_f(t_r + 20), θ_f(t_r + 30), θ_f(t_r + 40)."""
    channels, offsets = goal.channels_and_offsets(n_joints)
    T = len(s)
    t_r = (np.arange(T) // goal.period) * goal.period
    return np.concatenate([s[np.minimum(t_r + o, T - 1)][:, channels] for o in offsets], axis=1)


def _need_arm(n_joints: int, what: str) -> None:
    if n_joints != 3:
        raise ValueError(f"{what} need the 3-joint arm's kinematics, the data has {n_joints} joints")


def _each_arm(s: np.ndarray, n_joints: int, convert) -> np.ndarray:
    """s (..., 9) one arm or (..., 18) both, each arm's three interleaved channel triples (a, b, c) replaced by
    convert(a, b, c)."""
    _need_arm(n_joints, "task-space states")
    s = np.asarray(s, float)
    out = s.copy()
    for first in range(0, s.shape[-1], 9):
        for k, part in enumerate(convert(*(s[..., first + k:first + 9:3] for k in range(3)))):
            out[..., first + k:first + 9:3] = part
    return out


def task_space(s: np.ndarray, n_joints: int) -> np.ndarray:
    """Each arm's state (θ, ω, τ per joint) as its tip's (position, velocity, force per axis x, y, z), in the same
    interleaved layout: p = forward(θ) [m], v = J ω [m/s], and the force f [N] at the tip with τ = Jᵀ f (the
    simulated arm's closed-form kinematics). s: (..., 9) one arm or (..., 18) both."""
    def tip(q, w, tau):
        J = jacobian(q)
        return forward(q), (J @ w[..., None])[..., 0], np.linalg.solve(np.swapaxes(J, -1, -2), tau[..., None])[..., 0]
    return _each_arm(s, n_joints, tip)


def joint_space(x: np.ndarray, n_joints: int) -> np.ndarray:
    """The inverse of `task_space`; ValueError where a tip lies out of the arm's reach."""
    def joints(p, v, f):
        q = inverse(p)
        J = jacobian(q)
        return q, np.linalg.solve(J, v[..., None])[..., 0], (np.swapaxes(J, -1, -2) @ f[..., None])[..., 0]
    return _each_arm(x, n_joints, joints)


def time_warped(s: np.ndarray, rate: float) -> np.ndarray:
    """The sequence replayed `rate` times as fast: linear interpolation at steps 0, rate, 2·rate, …, and the
    velocity channels (ω: index ≡ 1 mod 3, both arms) scaled by rate; angles and torques are kept as they were."""
    T = len(s)
    steps = np.arange(0.0, T - 1 + 1e-9, rate)
    out = np.stack([np.interp(steps, np.arange(T), s[:, c]) for c in range(s.shape[1])], axis=1)
    out[:, 1::3] *= rate
    return out


def _touching(z: np.ndarray) -> np.ndarray:
    """Where a tip at heights z [m] touches: within 1 mm of its lowest point (the paper, in a writing sequence)."""
    return z <= z.min() + 1e-3


def height_shifted(s: np.ndarray, shift_mm: float, n_joints: int, descent: bool = False,
                   dt_s: float = MODEL_PERIOD_S, plane_mm: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The sequence (SI, one step per dt_s) as if the task stood shift_mm higher: both arms' joint angles moved so
    that each tip is that much higher at every step (the simulated arm's closed-form kinematics); velocities and
    torques kept as they were, since the contact torques, not the height, say when the pen touches.

    With descent, the sequence starts from the demonstrations' hover pose, as an episode recorded at that height
    would: everything before the follower's first contact (its tip first within 1 mm of its lowest point: the
    hold at hover and the descent) is stretched in time by the ratio of the depths, so the descent keeps about
    its speed; the shift grows along that part from 0 to shift_mm (from the first step, so the hold at hover
    drifts a little), and the velocities are scaled by the stretch and gain the rate of the added angles
    everywhere (small once the shift is constant: the added angles then change only with the pose).

    plane_mm moves both tips by (x, y) [mm] too, over the whole sequence: the task written elsewhere on the paper."""
    _need_arm(n_joints, "height shifts")
    follower = [3 * j for j in range(n_joints)]
    profile = np.full(len(s), shift_mm / 1000.0)
    if descent:
        z = forward(s[:, follower])[:, 2]
        contact = int(np.argmax(_touching(z)))
        depth = z[0] - z[contact]
        steps = int(round(contact * (depth - shift_mm / 1000.0) / depth)) if depth > 0 else 0
        if contact < 1 or steps < 1 or depth - shift_mm / 1000.0 < 2e-3:
            raise ValueError(f"height shift {shift_mm:+g} mm with descent: the sequence descends "
                             f"{1000 * depth:.1f} mm in {contact} steps before its first contact, too little "
                             "to leave 2 mm of descent")
        at = np.arange(steps) * contact / steps  # the descent's new steps, in its old steps
        stretched = np.stack([np.interp(at, np.arange(contact + 1), s[:contact + 1, c]) for c in range(s.shape[1])], 1)
        stretched[:, 1::3] *= contact / steps
        s = np.concatenate([stretched, s[contact:]])
        profile = shift_mm / 1000.0 * np.minimum(1.0, np.arange(len(s)) / steps)
    out = s.copy()
    for first in (0, 3 * n_joints):  # follower, leader
        angles = [first + 3 * j for j in range(n_joints)]
        tip = forward(s[:, angles])
        tip[:, 2] += profile
        tip[:, :2] += np.asarray(plane_mm) / 1000.0
        try:
            out[:, angles] = inverse(tip)
        except ValueError as e:
            raise ValueError(f"height shift {shift_mm:+g} mm: {str(e)[:200]}") from None
        if descent:
            out[:, [a + 1 for a in angles]] += np.gradient(out[:, angles] - s[:, angles], dt_s, axis=0)
    return out


def contact_lowered(s: np.ndarray, dip_mm: float, n_joints: int) -> np.ndarray:
    """The sequence (SI) with the follower's tip dip_mm lower wherever it touches (within 1 mm of its lowest point):
    as goals, where an upper layer that expects the paper lower than it is puts them. The leader, velocities and
    torques are kept."""
    _need_arm(n_joints, "lowered contacts")
    angles = [3 * j for j in range(n_joints)]
    tip = forward(s[:, angles])
    contact = _touching(tip[:, 2])
    tip[contact, 2] -= dip_mm / 1000.0
    out = s.copy()
    out[np.ix_(contact, angles)] = inverse(tip[contact])
    return out


def landing_lowered(s: np.ndarray, period: int, n_joints: int, share: float, periods: int = 1) -> np.ndarray:
    """The sequence (SI) with the follower's pose at the end of the refresh period in which its pen first lands
    (in the air at the period's start, touching at its end) moved down by `share` of a period's descent at the
    speed the tip had at the period's start: as a goal, where an upper layer that cannot see the paper may put it,
    a period ahead of a pen about to land (up to 10 mm under the paper at 25 mm/s and 0.4 s). With `periods` k,
    the goals of the k - 1 periods after it too, the dip fading linearly ((k - i) / k of it in the i-th), as an
    upper layer's goals rise back to the paper. The rest, the leader, velocities and torques are kept."""
    _need_arm(n_joints, "lowered landings")
    angles = [3 * j for j in range(n_joints)]
    tip = forward(s[:, angles])
    touching = _touching(tip[:, 2])
    out = s.copy()
    start = next((t for t in range(period, len(s) - period, period) if not touching[t] and touching[t + period]),
                 None)
    if start is not None:
        dip = share * period * max(0.0, tip[start - 1, 2] - tip[start, 2])  # [m]; the speed in m per step, down
        ends = [t for t in range(start + period, len(s), period)][:periods]
        tip[ends, 2] -= dip * (periods - np.arange(len(ends))) / periods
        out[np.ix_(ends, angles)] = inverse(tip[ends])
    return out


def model_tensors(sequences: list[np.ndarray], scheme: Scheme, n_joints: int, grid: int = 1,
                  goal: GoalSpec | None = None, grid_phases: bool = False,
                  goal_sources: list[np.ndarray] | None = None) -> dict[str, torch.Tensor]:
    """Pad to the longest sequence; `valid` marks (step, output) pairs whose target exists. A coarse layer reads
    every grid-th step from step 0, or, with grid_phases, from each of steps 0 … grid−1 (one sequence each). Goals
    are read from `goal_sources` (sequences of the same shapes) where given, else from the sequences."""
    phases = range(grid) if grid_phases else [0]
    seqs = [s[k::grid] for s in sequences for k in phases]
    sources = seqs if goal_sources is None else [s[k::grid] for s in goal_sources for k in phases]
    T = max(len(s) for s in seqs)
    S = len(seqs)
    inputs = np.zeros((S, T, scheme.d_in), np.float32)
    targets = np.zeros((S, T, scheme.d_out), np.float32)
    valid = np.zeros((S, T, scheme.d_out), bool)
    goals = np.zeros((S, T, goal.dim(n_joints)), np.float32) if goal else None
    for i, s in enumerate(seqs):
        n = len(s)
        inputs[i, :n] = s[:, list(scheme.inputs)]
        for j, (h, c) in enumerate(scheme.targets):
            targets[i, :n - h, j] = s[h:, c]
            valid[i, :n - h, j] = True
        if goal is not None:
            goals[i, :n] = goal_sequence(sources[i], goal, n_joints)
    out = {"inputs": torch.from_numpy(inputs), "targets": torch.from_numpy(targets), "valid": torch.from_numpy(valid)}
    if goals is not None:
        out["goals"] = torch.from_numpy(goals)
    return out


def labelled_tensors(labelled: list[tuple[np.ndarray, np.ndarray]], scheme: Scheme) -> dict[str, torch.Tensor]:
    """Sequences whose targets are given instead of read ahead in the sequence (DAgger: the states a policy
    visited, each labelled by an expert). Each pair, normalised: step vectors (K, D) read at step k, and
    futures (K, max horizon, D), whose [k, h − 1, c] is the target (h, c) at step k."""
    T = max(len(x) for x, _ in labelled)
    inputs = np.zeros((len(labelled), T, scheme.d_in), np.float32)
    targets = np.zeros((len(labelled), T, scheme.d_out), np.float32)
    valid = np.zeros((len(labelled), T, scheme.d_out), bool)
    for i, (x, future) in enumerate(labelled):
        inputs[i, :len(x)] = x[:, list(scheme.inputs)]
        for j, (h, c) in enumerate(scheme.targets):
            targets[i, :len(x), j] = future[:, h - 1, c]
        valid[i, :len(x)] = True
    return {"inputs": torch.from_numpy(inputs), "targets": torch.from_numpy(targets), "valid": torch.from_numpy(valid)}


def concatenated(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Two sets of padded sequences as one, padded to the longer (padding is never valid)."""
    if set(a) != set(b):
        raise ValueError(f"cannot join sequences with {sorted(a)} and {sorted(b)}")
    T = max(a["inputs"].shape[1], b["inputs"].shape[1])
    pad = lambda x: torch.nn.functional.pad(x, (0, 0, 0, T - x.shape[1]))  # noqa: E731
    return {k: torch.cat([pad(a[k]), pad(b[k])]) for k in a}


def hold_baseline_loss(sequences: list[np.ndarray], scheme: Scheme, grid: int = 1) -> float:
    """MSE of predicting "no change": every target s_{t+h}[c] by s_t[c]."""
    err, count = 0.0, 0
    for s in (q[::grid] for q in sequences):
        for h, c in scheme.targets:
            d = s[h:, c] - s[:-h, c]
            err += float(np.sum(d * d))
            count += len(d)
    return err / max(count, 1)
