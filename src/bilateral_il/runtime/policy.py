"""The policy a rig talks to: `reset()`, then `step(follower_state, t) -> leader_command` every model period
(20 ms), in SI units, the normaliser applied outside the model. A hierarchical policy refreshes its upper layer's
goal every 20 (Proposed I) or 10 (Proposed II) steps, in `_refresh_goal`; a lower layer can instead be driven by a
recorded follower trajectory (the paper's experiment 3 for Proposed II; a diagnosis for Proposed I)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..data.preprocess import MODEL_PERIOD_S, MinMaxNormaliser
from ..models import BilateralModel, GoalSpec, ModelConfig
from ..sim.kinematics import forward, inverse, jacobian
from ..training.data import joint_space, task_space
from ..training.runs import layer_dirs

CONTACT_FORCE_N = 0.12
"""The vertical force at the tip, estimated from the follower's reaction torques, above which the pen touches: in
closed-loop writing the estimate stays under 0.14 N in the air (99.9 % of model steps) and over 0.12 N in 99 % of
the steps that press harder than 0.15 N."""


class PolicyError(ValueError):
    """A run folder or checkpoint that cannot make a policy; the message names it."""


def _checkpoint_epochs(layer_dir: Path) -> list[int]:
    return sorted(int(p.stem.split("-")[1]) for p in (Path(layer_dir) / "checkpoints").glob("epoch-*.pt"))


def _checkpoint_path(layer_dir: Path, checkpoint: int | None) -> Path:
    if checkpoint is None:
        path = layer_dir / "last.pt"
    else:
        path = layer_dir / "checkpoints" / f"epoch-{checkpoint:06d}.pt"
    if not path.exists():
        have = _checkpoint_epochs(layer_dir)
        raise PolicyError(f"{path}: no such checkpoint" + (f" (have epochs {', '.join(map(str, have))})" if have else ""))
    return path


def member_checkpoint(layer_dir: Path, checkpoint: int | None) -> int | None:
    """The epoch an ensemble member other than the first runs at for the ensemble's `checkpoint`: that one, or,
    where the member has none (its time budget ended it at another epoch), its checkpoint nearest to it."""
    have = _checkpoint_epochs(layer_dir)
    if checkpoint is None or checkpoint in have or not have:
        return checkpoint
    return min(have, key=lambda e: (abs(e - checkpoint), e))


def load_layer(layer_dir: Path, checkpoint: int | None = None) -> tuple[BilateralModel, MinMaxNormaliser, dict]:
    layer_dir = Path(layer_dir)
    if not (layer_dir / "config.json").exists() or not (layer_dir / "normaliser.json").exists():
        raise PolicyError(f"{layer_dir}: no trained model here (config.json and normaliser.json are missing)")
    config = json.loads((layer_dir / "config.json").read_text())
    model = BilateralModel(ModelConfig.from_dict(config["model"]))
    state = torch.load(_checkpoint_path(layer_dir, checkpoint), weights_only=False)
    model.load_state_dict(state["model"])
    model.eval()
    return model, MinMaxNormaliser.load(layer_dir / "normaliser.json"), config


class _Layer:
    """One model with its normaliser and recurrent state, stepped on the normalised step vector s = [F, L]."""

    def __init__(self, model: BilateralModel, normaliser: MinMaxNormaliser):
        self.model, self.norm = model, normaliser
        self.inputs = list(model.scheme.inputs)
        self.n = model.config.n_joints
        self.task_space = model.config.task_space
        self.reset()

    def reset(self) -> None:
        self.state = self.model.init_state(1)
        self.t = 0

    def step(self, s: np.ndarray, goal: np.ndarray | None = None, previous: np.ndarray | None = None) -> np.ndarray:
        """`previous`: this layer's last prediction, fed back into the slots its scheme feeds back."""
        x = torch.as_tensor(s[self.inputs], dtype=torch.float32)[None]
        if previous is not None:
            x = self.model.feed_back(x, torch.as_tensor(previous, dtype=torch.float32)[None])
        g = None if goal is None else torch.as_tensor(goal, dtype=torch.float32)[None]
        with torch.no_grad():
            y, self.state = self.model.step(x, self.state, self.t, g)
        self.t += 1
        return y[0].numpy().astype(float)


class Policy:
    """A flat model or a hierarchy from a run folder (see training/runs.py). `checkpoint` picks the epoch of the
    flat model or of the lower layer (the layers train for different numbers of epochs, as in the paper);
    `upper_checkpoint` the upper layer's. None: the last. An ensemble runs at its first member's checkpoint, each
    other member at its own nearest to it (`member_checkpoint`). `upper_measure_every` N (deviation, option): the upper
    layer reads the measured follower state only at every N-th refresh and its own previous prediction at the
    others, the feeding rule it was trained with at autoregressive number N; 1 (the paper): always measured.
    `goal_floor_mm` (deviation, option; Proposed I on a horizontal surface): while the follower's estimated tip force
    says the pen touches, the lower layer's goal lies at most this far under the tip, as the demonstrations' goals
    do (the follower cannot go into the paper). An upper layer cannot see the paper and sets goals up to a period's
    descent under it; a joint-space servo towards such a goal slides the pressed pen along the paper. None (the
    paper): the goal as the upper layer sets it. It uses the arm's kinematics (sim/kinematics.py)."""

    def __init__(self, run: Path, checkpoint: int | None = None, drive_lower_with: np.ndarray | None = None,
                 upper_checkpoint: int | None = None, upper_measure_every: int = 1,
                 goal_floor_mm: float | None = None):
        if upper_measure_every < 1:
            raise PolicyError(f"upper_measure_every must be >= 1, got {upper_measure_every}")
        if goal_floor_mm is not None and not goal_floor_mm >= 0:
            raise PolicyError(f"goal_floor_mm must be >= 0 mm under the tip, got {goal_floor_mm}")
        self.upper_measure_every = upper_measure_every
        self.goal_floor_mm = goal_floor_mm
        run = Path(run)
        if not (run / "config.json").exists():
            raise PolicyError(f"{run}: not a run folder (no config.json)")
        manifest = json.loads((run / "config.json").read_text())
        self.hierarchy = manifest.get("kind") == "hierarchy"
        self.uppers: list[_Layer] = []
        more_lowers = []
        if self.hierarchy:
            at = lambda i, d, c: c if i == 0 else member_checkpoint(run / d, c)  # noqa: E731
            (lower, norm, cfg), *more_lowers = [load_layer(run / d, at(i, d, checkpoint))
                                                for i, d in enumerate(layer_dirs(manifest, "lower"))]
            if drive_lower_with is None:
                self.uppers = [_Layer(*load_layer(run / d, at(i, d, upper_checkpoint))[:2])
                               for i, d in enumerate(layer_dirs(manifest, "upper"))]
            self.upper_period = {"prop1": 20, "prop2": 10}[manifest["model"]]
        else:
            lower, norm, cfg = load_layer(run, checkpoint)
            if drive_lower_with is not None:
                raise PolicyError(f"{run}: --drive-lower-with needs a hierarchy's run (Proposed I or II), this is flat")
        self.lower = _Layer(lower, norm)
        self.lowers = [self.lower] + [_Layer(m, nm) for m, nm, _ in more_lowers]  # an ensemble's: each on its own
        self._upper_channels = [c for _, c in self.uppers[0].model.scheme.targets] if self.uppers else []
        self.goal: GoalSpec | None = lower.config.goal
        if drive_lower_with is not None and np.shape(drive_lower_with)[1:] != (3 * lower.config.n_joints,):
            raise PolicyError(f"{run}: --drive-lower-with needs the follower state (T, {3 * lower.config.n_joints}), "
                              f"got shape {np.shape(drive_lower_with)}")
        self.n = lower.config.n_joints
        if goal_floor_mm is not None and (self.goal is None or self.goal.kind != "state" or self.n != 3):
            raise PolicyError(f"{run}: a goal floor needs a Proposed I run of the 3-joint arm (its goals are "
                              f"follower states)")
        if self.goal is not None:
            self._goal_channels, self._goal_offsets = self.goal.channels_and_offsets(self.n)
            # the goal's θ entries (j1.pos, j2.pos, …) and their channels, where a goal floor raises it
            self._goal_angles = [i for i, c in enumerate(self._goal_channels) if c % 3 == 0]
            self._goal_angle_channels = [self._goal_channels[i] for i in self._goal_angles]
        self.scheme = lower.scheme
        self.config = cfg
        self.trajectory = None if drive_lower_with is None else np.asarray(drive_lower_with, float)
        self.reset()

    model_period_s = MODEL_PERIOD_S

    def reset(self) -> None:
        for layer in self.lowers + self.uppers:
            layer.reset()
        # per lower layer, normalised [F_t, L_t], L_t its previous prediction
        self._s = [np.zeros(6 * self.n) for _ in self.lowers]
        self._raw = np.zeros(6 * self.n)  # [F_t, 0] in SI
        self._goals: list[np.ndarray] | None = None  # per lower layer, in its units
        self._upper_predictions: list[np.ndarray | None] = [None] * len(self.uppers)
        self._started = False

    @property
    def _goal(self) -> np.ndarray | None:
        """The goal in the (first) lower layer's units."""
        return None if self._goals is None else self._goals[0]

    def _refresh_goal(self, t: int) -> None:
        """Every upper period: the upper layer (on its own step counter) or the given trajectory sets the goal."""
        period = self.goal.period
        if t % period != 0 and self._goals is not None:
            return
        if self.trajectory is not None:  # experiment 3: goals from a recorded follower trajectory
            channels, last = self._goal_channels, len(self.trajectory) - 1
            rows = self.trajectory[[min(t + o, last) for o in self._goal_offsets]][:, channels]
            self._goals = [lower.norm.normalise(rows, channels).reshape(-1) for lower in self.lowers]
            return
        measured = self.uppers[0].t % self.upper_measure_every == 0  # on the upper layer's own step counter
        n3 = 3 * self.n  # the upper layers read the follower's state alone (the leader's part of _raw stays 0)
        tip_state = (np.concatenate([task_space(self._raw[:n3], self.n), self._raw[n3:]])
                     if any(u.task_space for u in self.uppers) else None)
        channels, goals = self._upper_channels, []  # per upper layer, its goal in each lower layer's units
        for i, upper in enumerate(self.uppers):
            x = upper.norm.normalise(tip_state if upper.task_space else self._raw)  # F_t^res in this upper's units
            y = self._upper_predictions[i] = upper.step(x, previous=None if measured else self._upper_predictions[i])
            if upper.task_space:  # the tip's predicted state, back in joint space
                try:
                    si = joint_space(upper.norm.denormalise(y, channels), self.n)
                except ValueError:  # out of reach, or a singular pose: the goal is where the follower is
                    si = self._raw[channels]
                goals.append([lower.norm.normalise(si, channels) for lower in self.lowers])
            else:
                goals.append([upper.norm.convert(y, channels, lower.norm) for lower in self.lowers])
        # Proposed I: F̂_{t+20}; Proposed II: θ̂_f(t+10 … t+40), from each upper's units to each lower's (the layers
        # may have been fit on different data), averaged over the upper layers
        self._goals = [np.mean([g[k] for g in goals], axis=0) for k in range(len(self.lowers))]

    def goal_tip(self) -> np.ndarray:
        """The tool tip [m] at the joint angles of the goal now set (Proposed I on the 3-joint arm; the first lower
        layer's copy, before any goal floor)."""
        if self._goals is None or self.goal.kind != "state" or self.n != 3:
            raise PolicyError("goal_tip needs a Proposed I policy of the 3-joint arm with a goal set (after a step)")
        return forward(self.lower.norm.denormalise(self._goals[0][self._goal_angles], self._goal_angle_channels))

    def _goals_on_paper(self, follower_state: np.ndarray) -> list[np.ndarray]:
        """The goals with their tip raised to `goal_floor_mm` under the follower's tip while the pen touches."""
        q, tau = follower_state[0::3], follower_state[2::3]
        try:
            force_z = -np.linalg.solve(jacobian(q).T, tau)[2]  # τ̂ = -Jᵀ f: the force the paper pushes up with
        except np.linalg.LinAlgError:  # a singular pose: no estimate
            return self._goals
        if force_z < CONTACT_FORCE_N:
            return self._goals
        goal_tip = self.goal_tip()
        floor_z = forward(q)[2] - 1e-3 * self.goal_floor_mm
        if goal_tip[2] >= floor_z:
            return self._goals
        try:
            raised = inverse(np.array([goal_tip[0], goal_tip[1], floor_z]))  # joint angles in rad
        except ValueError:  # out of reach: leave the goal as set
            return self._goals
        angles, angle_channels = self._goal_angles, self._goal_angle_channels
        out = []
        for lower, goal in zip(self.lowers, self._goals):
            goal = goal.copy()
            goal[angles] = lower.norm.normalise(raised, angle_channels)
            out.append(goal)
        return out

    def step(self, follower_state: np.ndarray, t: int) -> np.ndarray:
        """follower_state (3·joints,) in SI at model step t → the leader command for step t+1 (3·joints,) in SI;
        a lower-layer ensemble's commands averaged."""
        n3 = 3 * self.n
        self._raw[:n3] = follower_state
        if self.goal is not None:
            self._refresh_goal(t)
        goals = self._goals if self.goal_floor_mm is None else self._goals_on_paper(follower_state)
        commands = []
        for k, (lower, s) in enumerate(zip(self.lowers, self._s)):
            s[:n3] = lower.norm.normalise(follower_state, slice(0, n3))
            if not self._started:  # no prediction yet: the leader is where the follower is
                s[n3:] = lower.norm.normalise(follower_state, slice(n3, None))
            y = lower.step(s, None if goals is None else goals[k])
            predicted = np.zeros(6 * self.n)
            for j, (h, c) in enumerate(self.scheme.targets):
                if h == 1:
                    predicted[c] = y[j]
            if any(c >= n3 for _, c in self.scheme.targets):
                s[n3:] = predicted[n3:]  # L̂_{t+1}: the FL2FL input at the next step
            commands.append(lower.norm.denormalise(predicted[n3:], slice(n3, None)))
        self._started = True
        return np.mean(commands, axis=0)


class OraclePolicy:
    """A recorded leader trajectory through the policy interface: at model step t, the leader state recorded at
    t+1 (the model's target), read at the model period; held at its last sample after the recording ends."""

    model_period_s = MODEL_PERIOD_S

    def __init__(self, leader: np.ndarray, fps: float = 1000.0, phase: int = 0):
        stride = int(round(fps * self.model_period_s))
        self.leader = np.asarray(leader, float)[phase::stride]

    def reset(self) -> None:
        pass

    def step(self, follower_state: np.ndarray, t: int) -> np.ndarray:
        return self.leader[min(t + 1, len(self.leader) - 1)]


class FrozenPolicy:
    """Holds one leader state forever: a policy that must fail."""

    model_period_s = MODEL_PERIOD_S

    def __init__(self, leader_state: np.ndarray):
        self.state = np.asarray(leader_state, float)

    def reset(self) -> None:
        pass

    def step(self, follower_state: np.ndarray, t: int) -> np.ndarray:
        return self.state
