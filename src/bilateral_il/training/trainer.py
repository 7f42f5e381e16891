"""Training with the autoregressive number: seed → data → model → optimiser → loop → save (paper §II-F).

Full-sequence BPTT (chunk = None) or chunked BPTT that carries the recurrent state, the last prediction and the
step counter t across chunks. Adam. Checkpoints every K epochs, all kept; a killed run resumes from its last
checkpoint and ends with the same weights as an uninterrupted one (the batch order of epoch e is drawn from
(seed, e), not from a running generator).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from tqdm import tqdm

from ..models import BilateralModel


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 100
    ar: int = 1
    """N, the autoregressive number: ground truth when t mod N == 0, the model's own prediction otherwise."""
    lr: float = 3e-3
    batch_size: int = 16
    chunk: int | None = None
    """BPTT chunk in model steps (one Adam update per chunk, state and t carried on); None, as `bil train` and
    `bil experiment` train, back-propagates through the whole sequence."""
    checkpoint_every: int = 10
    seed: int = 0
    val_fraction: float = 0.2
    grad_clip: float | None = 1.0
    """Deviation (option): global gradient-norm clipping; the paper does not say. None turns it off."""
    angle_weight: float = 1.0
    """Deviation (option): weight of the joint-angle targets in the training loss (validation stays plain MSE).
    1 is the paper's plain MSE, where the noisier velocity and torque channels dominate."""
    goal_noise: float = 0.0
    """Deviation (option): a lower layer trains on goals plus Gaussian noise of this standard deviation (normalised
    units), one draw per goal and refresh period, as an upper layer's errors are; 0 (the paper): the true goals."""
    goal_dip_mm: float = 0.0
    """Deviation (option, writing): a lower layer trains with the goals whose follower touches the paper moved
    down by a dip drawn per sequence, uniform up to this many mm (see `contact_lowered`), its targets unchanged:
    in closed loop an upper layer unsure of the paper's height puts its goals under it as the pen lands, and a
    lower layer that follows them there presses the pen sideways; 0 (the paper): the true goals."""
    goal_landing_dip_periods: int = 0
    """Deviation (option, writing): a lower layer trains with the goal of the refresh period in which the pen first
    lands, and of the periods after it up to this many in all, moved down by a share (drawn per sequence, uniform
    in [0, 1]) of a period's descent, fading over those periods (see `landing_lowered`), its targets unchanged:
    the goals an upper layer sets around the landing on a paper it cannot see, up to 10 mm under it. 0 (the
    paper): the true goals."""
    input_noise: float = 0.0
    """Deviation (option): Gaussian noise of this standard deviation (normalised units) on every measured input
    during training, targets unchanged, so that the model learns to recover from states off the demonstrations;
    0 (the paper): none."""
    velocity_input_noise: float | None = None
    """The same for the velocity inputs alone (None: input_noise): the measured velocity is what differs most
    between a closed loop and the demonstrations."""
    torque_input_noise: float | None = None
    """The same for the torque inputs alone (None: input_noise): noise that hides the contact torques also hides
    where the paper is."""
    time_warps: tuple[float, ...] = ()
    """Deviation (option): also train on every training sequence replayed at these speed factors (e.g. 0.8, 1.25),
    so that a layer cannot tell where it is in the task from the time alone; () (the paper): none."""
    height_shifts_mm: tuple[float, ...] = ()
    """Deviation (option): also train on every training sequence with both tips moved up by each of these
    heights (e.g. -12, 12; see `height_shifted`), so that a layer learns where the paper is from the contact
    torques rather than from the three trained heights; () (the paper): none."""
    height_shift_descent: bool = False
    """With height_shifts_mm: each shifted sequence starts from the demonstrations' hover pose, its approach (all
    before the first contact) stretched to the new depth at about their speed (see `height_shifted`), as an
    episode at an untrained height starts; off: the whole sequence is shifted, hover pose included."""
    height_shift_plane_mm: float = 0.0
    """With height_shifts_mm: each shifted sequence also moves in the paper's plane by (x, y) drawn uniformly
    within ±this [mm] (one draw per sequence and shift, from the seed), so that the layer reads the height alike
    wherever the tip is: an arm pressed towards a goal under the paper slides its pen along +x, and a layer that
    reads a tip 15 mm along +x as 9 mm lower follows it down. 0: shifted in height alone."""
    grid_phases: bool = False
    """Deviation (option): a coarse layer (an upper layer on the 20- or 10-step grid) trains on every phase of its
    grid, as decimation keeps every phase of the 1 kHz record: grid times the sequences. Off: phase 0 only."""

    def __post_init__(self):
        if self.ar < 1:
            raise ValueError(f"the autoregressive number must be >= 1, got {self.ar}")
        if self.epochs < 1 or self.batch_size < 1 or self.checkpoint_every < 1:
            raise ValueError(f"epochs {self.epochs}, batch_size {self.batch_size} and checkpoint_every "
                             f"{self.checkpoint_every} must be >= 1")
        if self.goal_dip_mm < 0:
            raise ValueError(f"the goal dip must be >= 0 mm, got {self.goal_dip_mm}")
        if self.goal_landing_dip_periods < 0:
            raise ValueError(f"goal_landing_dip_periods must be >= 0, got {self.goal_landing_dip_periods}")
        if self.goal_dip_mm and self.goal_landing_dip_periods:
            raise ValueError("goal_dip_mm and goal_landing_dip_periods lower the goals two ways; choose one")
        if min(self.goal_noise, self.input_noise, self.velocity_input_noise or 0.0, self.torque_input_noise or 0.0) < 0:
            raise ValueError(f"noise standard deviations must be >= 0, got goal {self.goal_noise}, input "
                             f"{self.input_noise}, velocity {self.velocity_input_noise}, torque {self.torque_input_noise}")
        if any(r <= 0 for r in self.time_warps):
            raise ValueError(f"time warps must be > 0, got {self.time_warps}")
        object.__setattr__(self, "time_warps", tuple(float(r) for r in self.time_warps))
        object.__setattr__(self, "height_shifts_mm", tuple(float(h) for h in self.height_shifts_mm))
        if self.height_shift_plane_mm < 0 or (self.height_shift_plane_mm and not self.height_shifts_mm):
            raise ValueError(f"height_shift_plane_mm (--upper-height-shift-plane-mm) must be >= 0 and needs height "
                             f"shifts (--upper-height-shifts-mm), got {self.height_shift_plane_mm}")
        if self.height_shift_descent and not self.height_shifts_mm:
            raise ValueError("height_shift_descent (--upper-height-shift-descent) needs height shifts "
                             "(--upper-height-shifts-mm)")
        if self.chunk is not None and self.chunk < 1:
            raise ValueError(f"chunk must be >= 1 or None, got {self.chunk}")

    def to_dict(self) -> dict:
        return asdict(self)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
               weights: torch.Tensor | None = None) -> torch.Tensor:
    v = valid.float()
    w = v if weights is None else v * weights
    return ((pred - target) ** 2 * w).sum() / v.sum().clamp_min(1.0)


def target_weights(model: BilateralModel, angle_weight: float) -> torch.Tensor | None:
    """Per output: angle_weight for a joint angle (channel index ≡ 0 mod 3), 1 otherwise; None when all are 1."""
    if angle_weight == 1.0:
        return None
    return torch.tensor([angle_weight if c % 3 == 0 else 1.0 for _, c in model.scheme.targets])


def run_sequences(model: BilateralModel, batch: dict, ar: int, chunk: int | None, optimiser=None,
                  grad_clip: float | None = None, weights: torch.Tensor | None = None) -> float:
    """One pass over a batch of sequences; with an optimiser, one update per chunk. Returns the mean loss."""
    inputs, targets, valid, goals = batch["inputs"], batch["targets"], batch["valid"], batch.get("goals")
    B, T, _ = inputs.shape
    chunk = T if chunk is None else chunk
    state, previous = model.init_state(B), None
    total, weight = 0.0, 0.0
    for t0 in range(0, T, chunk):
        sl = slice(t0, min(T, t0 + chunk))
        g = None if goals is None else goals[:, sl]
        pred, state, previous = model.unroll(inputs[:, sl], state, t0, ar, g, previous)
        loss = masked_mse(pred, targets[:, sl], valid[:, sl], weights)
        w = float(valid[:, sl].sum())
        if optimiser is not None and w > 0:
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            optimiser.step()
            state = tuple(s.detach() for s in state)  # truncated BPTT: the state and t carry on, the graph does not
            previous = previous.detach()
        total += float(loss.detach()) * w
        weight += w
    return total / max(weight, 1.0)


def input_noise_std(model: BilateralModel, cfg: TrainConfig) -> np.ndarray | None:
    """Per input slot: the training noise's standard deviation (angle, velocity, torque slots: index ≡ 0, 1, 2
    mod 3), None if none."""
    pick = lambda std: cfg.input_noise if std is None else std  # noqa: E731
    by_kind = (cfg.input_noise, pick(cfg.velocity_input_noise), pick(cfg.torque_input_noise))
    std = np.array([by_kind[c % 3] for c in model.scheme.inputs], np.float32)
    return std if std.any() else None


def noisy_goals(goals: torch.Tensor, period: int, std: float, rng: np.random.Generator) -> torch.Tensor:
    """goals (B, T, G) plus noise that is constant over each refresh period [k·period, (k+1)·period)."""
    B, T, G = goals.shape
    blocks = rng.standard_normal((B, -(-T // period), G)).astype(np.float32) * std
    return goals + torch.from_numpy(np.repeat(blocks, period, axis=1)[:, :T])


def batches(n: int, batch_size: int, seed: int, epoch: int) -> list[np.ndarray]:
    order = np.random.default_rng([seed, epoch]).permutation(n)
    return [order[i:i + batch_size] for i in range(0, n, batch_size)]


def evaluate(model: BilateralModel, data: dict, ar: int) -> float:
    with torch.no_grad():
        return run_sequences(model, data, ar, None)


def train(model: BilateralModel, train_data: dict, val_data: dict, cfg: TrainConfig, start_epoch: int = 0,
          optimiser: torch.optim.Optimizer | None = None, on_epoch=None, progress: bool = True,
          budget_s: float | None = None) -> torch.optim.Optimizer:
    """Epochs start_epoch+1 … cfg.epochs. on_epoch(epoch, train_loss, val_loss or None, wall_s, optimiser, share) is
    called after each (the caller writes logs and checkpoints); wall_s is the epoch's training time, without its
    validation pass. budget_s: training seconds left; the epoch that spends them ends after that batch, with
    `share` < 1 the part of its batches trained (one epoch of a big model can take many budgets)."""
    optimiser = optimiser or torch.optim.Adam(model.parameters(), lr=cfg.lr)
    n = train_data["inputs"].shape[0]
    bar = tqdm(range(start_epoch + 1, cfg.epochs + 1), initial=start_epoch, total=cfg.epochs, desc="train",
               unit="epoch", disable=not progress)
    weights = target_weights(model, cfg.angle_weight)
    noise = cfg.goal_noise > 0 and "goals" in train_data
    input_std = input_noise_std(model, cfg)
    spent = 0.0
    for epoch in bar:
        t0 = time.perf_counter()
        model.train()
        rng = np.random.default_rng([cfg.seed, epoch, 1])
        losses = []
        order = batches(n, cfg.batch_size, cfg.seed, epoch)
        for idx in order:
            if losses and budget_s is not None and spent + time.perf_counter() - t0 >= budget_s:
                break
            batch = {k: v[idx] for k, v in train_data.items()}
            if noise:
                batch["goals"] = noisy_goals(batch["goals"], model.config.goal.period, cfg.goal_noise, rng)
            if input_std is not None:
                batch["inputs"] = batch["inputs"] + torch.from_numpy(
                    rng.standard_normal(batch["inputs"].shape).astype(np.float32) * input_std)
            losses.append(run_sequences(model, batch, cfg.ar, cfg.chunk, optimiser, cfg.grad_clip, weights))
        train_loss = float(np.mean(losses))
        wall = time.perf_counter() - t0  # training time: the validation pass is not counted
        spent += wall
        share = len(losses) / len(order)
        val_loss = None
        if epoch % cfg.checkpoint_every == 0 or epoch == cfg.epochs:
            model.eval()
            val_loss = evaluate(model, val_data, cfg.ar)
        bar.set_postfix(loss=f"{train_loss:.2e}", val=f"{val_loss:.2e}" if val_loss is not None else "-")
        if on_epoch is not None:
            on_epoch(epoch, train_loss, val_loss, wall, optimiser, share)
    return optimiser
