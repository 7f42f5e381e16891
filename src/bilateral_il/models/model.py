"""A bilateral model: a recurrent core with a scheme (what it reads and predicts) and, for a lower layer, a goal
input. Pure torch on normalised tensors; the step counter t (model steps from the start of the episode) is
explicit, and every clock (CW-RNN, FS-RNN, the autoregressive number, the goal refresh) reads it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from .cwrnn import CWRNNCore
from .fsrnn import FSRNNCore
from .lstm import LSTMCore
from .mtrnn import MTRNNCore
from .schemes import GoalSpec, Scheme, make_scheme

CORES = {"lstm": LSTMCore, "mtrnn": MTRNNCore, "cwrnn": CWRNNCore, "fsrnn": FSRNNCore}


@dataclass(frozen=True)
class ModelConfig:
    core: str
    """lstm, mtrnn, cwrnn or fsrnn."""
    scheme: str
    """f2l, fl2fl, f2fl, upper1, upper2."""
    n_joints: int
    core_kwargs: dict = field(default_factory=dict)
    """Sizes: lstm hidden/layers, mtrnn fast/slow/tau_*, cwrnn hidden/modules, fsrnn hidden/slow_period."""
    goal: GoalSpec | None = None
    residual: bool = False
    """Deviation (option): predict each target as the follower's present value of the same channel plus a
    learned change (the leader's torque as minus the follower's, as 4ch control makes it); needs a normaliser that
    shares one range between leader and follower (MinMaxNormaliser.fit(shared=True)). Off in the paper."""
    task_space: bool = False
    """Deviation (option, a Proposed I upper layer of the 3-joint arm): the layer reads and predicts each arm's state
    as its tool tip's position, velocity and force (training/data.py `task_space`), so that a letter is the same
    path at every paper height; the model is unchanged, the data and the policy convert. Off in the paper."""

    def __post_init__(self):
        if self.core not in CORES:
            raise ValueError(f"unknown model core {self.core!r}: expected one of {', '.join(CORES)}")
        scheme = make_scheme(self.scheme, self.n_joints)
        if self.core == "mtrnn" and scheme.d_in + self.goal_dim != scheme.d_out:
            raise ValueError(f"MTRNN needs equal input and output sizes: scheme {self.scheme} reads "
                             f"{scheme.d_in + self.goal_dim} and predicts {scheme.d_out} values (use f2l or fl2fl)")

    @property
    def goal_dim(self) -> int:
        return 0 if self.goal is None else self.goal.dim(self.n_joints)

    def to_dict(self) -> dict:
        d = asdict(self)
        if not self.task_space:  # runs written before the option existed stay the same run
            del d["task_space"]
        return d

    @staticmethod
    def from_dict(d: dict) -> "ModelConfig":
        goal = GoalSpec(**d["goal"]) if d.get("goal") else None
        return ModelConfig(d["core"], d["scheme"], d["n_joints"], dict(d.get("core_kwargs", {})), goal,
                           bool(d.get("residual", False)), bool(d.get("task_space", False)))


class BilateralModel(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.scheme: Scheme = make_scheme(config.scheme, config.n_joints)
        self.core = CORES[config.core](self.scheme.d_in + config.goal_dim, self.scheme.d_out, **config.core_kwargs)
        fb = self.scheme.feedback
        self.register_buffer("fb_out", torch.tensor([o for o, _ in fb], dtype=torch.long))
        self.register_buffer("fb_in", torch.tensor([i for _, i in fb], dtype=torch.long))
        slots, signs = self.scheme.follower_base() if config.residual else ([], [])
        self.register_buffer("base_slot", torch.tensor(slots, dtype=torch.long))
        self.register_buffer("base_sign", torch.tensor(signs, dtype=torch.float32))

    def _base(self, x: torch.Tensor) -> torch.Tensor | float:
        """The residual option's starting point for each target: ± the present follower value of its channel."""
        return x.index_select(-1, self.base_slot) * self.base_sign if self.config.residual else 0.0

    def init_state(self, batch: int):
        return self.core.init_state(batch)

    def step(self, x: torch.Tensor, state, t: int, goal: torch.Tensor | None = None):
        """x (B, d_in) normalised inputs at model step t (and the goal (B, G) for a lower layer) → ŷ (B, d_out)."""
        base = self._base(x)
        if goal is not None:
            x = torch.cat([x, goal], dim=1)
        y, state = self.core.step(x, state, t)
        return y + base, state

    def feed_back(self, x: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        """The scheduled-sampling input: x with its fed-back slots replaced by the previous prediction."""
        if len(self.fb_in) == 0:
            return x
        return x.index_copy(1, self.fb_in, previous.index_select(1, self.fb_out))

    def unroll(self, inputs: torch.Tensor, state, t0: int, ar: int, goals: torch.Tensor | None = None,
               previous: torch.Tensor | None = None):
        """Scheduled sampling with the blockwise autoregressive number N = ar (paper §II-F): at model step t the
        input is the ground truth when t mod N == 0, else the model's own prediction for the fed-back channels.

        inputs (B, T, d_in), goals (B, T, G) → predictions (B, T, d_out), state, last prediction."""
        T = inputs.shape[1]
        fused = hasattr(self.core, "sequence") and (ar == 1 or len(self.fb_in) == 0)
        if fused:  # teacher forcing: one fused call
            x = inputs if goals is None else torch.cat([inputs, goals], dim=2)
            y, state = self.core.sequence(x, state, t0)
            y = y + self._base(inputs)
            return y, state, y[:, -1]
        outs = []
        for k in range(T):
            t = t0 + k
            x = inputs[:, k]
            if t % ar != 0 and previous is not None:
                x = self.feed_back(x, previous)
            previous, state = self.step(x, state, t, None if goals is None else goals[:, k])
            outs.append(previous)
        return torch.stack(outs, dim=1), state, previous
