"""The paper's preprocessing (§II-B): decimation to the 20 ms model period, keeping every rejected phase as its own
sequence (data augmentation), and min–max normalisation fitted on the training episodes only.

A sequence is (T, 6·joints): the follower state F_t then the leader state L_t, each j1.pos, j1.vel, j1.torque, ….
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import atomic_path
from .episode import Episode, channel_names

MODEL_PERIOD_S = 0.02  # the seed paper's 20 ms
NORMALISER_VERSION = 1


def decimation_factor(fps: float, model_period_s: float = MODEL_PERIOD_S) -> int:
    """Samples per model step; the recording rate must divide into the model period."""
    factor = fps * model_period_s
    if abs(factor - round(factor)) > 1e-9 or round(factor) < 1:
        raise ValueError(f"a {fps:g} Hz recording cannot be decimated to a {1000 * model_period_s:g} ms model "
                         "period (need an integer number of samples per step)")
    return int(round(factor))


def decimate(episode: Episode, model_period_s: float = MODEL_PERIOD_S) -> list[np.ndarray]:
    """All `factor` phases of the episode at the model period: phase p takes samples p, p + factor, …"""
    factor = decimation_factor(episode.fps, model_period_s)
    both = np.concatenate([episode.follower, episode.leader], axis=1)
    steps = episode.length // factor
    if steps < 2:
        raise ValueError(f"episode of {episode.length} samples is shorter than two model steps")
    return [both[p:p + steps * factor:factor] for p in range(factor)]


def split_episodes(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[list[int], list[int]]:
    """Train/validation split by episode, never by phase (the phases of one episode are near-duplicates)."""
    if n < 2:
        raise ValueError(f"need at least 2 episodes to split into training and validation, got {n}")
    order = rng.permutation(n)
    n_val = min(n - 1, max(1, int(round(val_fraction * n))))
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


@dataclass(frozen=True)
class MinMaxNormaliser:
    """x ↦ 2(x − min)/(max − min) − 1 per channel, to [−1, 1]; saved beside the model, never inside it."""

    channels: tuple[str, ...]
    minimum: np.ndarray
    maximum: np.ndarray

    @staticmethod
    def fit(sequences: list[np.ndarray], n_joints: int, robust_quantile: float | None = None,
            shared: bool = False, task_space: bool = False) -> "MinMaxNormaliser":
        """`task_space`: the sequences hold tip states (training/data.py `task_space`), named tip.x.pos, …"""
        x = np.concatenate(sequences)
        if robust_quantile is None:
            lo, hi = x.min(0), x.max(0)
        else:  # Deviation (option): ranges from quantiles, so rare spikes do not squeeze the rest (spec §12 point 9)
            lo, hi = np.quantile(x, robust_quantile, axis=0), np.quantile(x, 1 - robust_quantile, axis=0)
        if shared:  # one range per quantity for leader and follower, torques symmetric about 0 (so −τ maps to −x)
            n3 = 3 * n_joints
            lo = np.tile(np.minimum(lo[:n3], lo[n3:]), 2)
            hi = np.tile(np.maximum(hi[:n3], hi[n3:]), 2)
            torque = np.arange(2, 2 * n3, 3)
            bound = np.maximum(np.abs(lo[torque]), np.abs(hi[torque]))
            lo[torque], hi[torque] = -bound, bound
        arm = [f"tip.{a}.{q}" for a in "xyz" for q in ("pos", "vel", "force")] if task_space else channel_names(n_joints)
        names = tuple(f"follower.{c}" for c in arm) + tuple(f"leader.{c}" for c in arm)
        return MinMaxNormaliser(names, lo, hi)

    @property
    def _span(self) -> np.ndarray:
        span = self.maximum - self.minimum
        return np.where(span > 1e-12, span, 1.0)  # a constant channel maps to −1, not to a division by zero

    def normalise(self, x: np.ndarray, channels: list[int] | slice = slice(None)) -> np.ndarray:
        """x's last axis holds these channels (by default all of them, in order)."""
        return 2.0 * (x - self.minimum[channels]) / self._span[channels] - 1.0

    def denormalise(self, y: np.ndarray, channels: list[int] | slice = slice(None)) -> np.ndarray:
        return (y + 1.0) / 2.0 * self._span[channels] + self.minimum[channels]

    def convert(self, y: np.ndarray, channels: list[int], to: "MinMaxNormaliser") -> np.ndarray:
        """Values of these channels, normalised by this normaliser, normalised by `to` instead."""
        return to.normalise(self.denormalise(y, channels), channels)

    def check_channels(self, channels: tuple[str, ...] | list[str], where: str = "the data") -> None:
        if tuple(channels) != self.channels:
            raise ValueError(f"normaliser channels {list(self.channels)[:3]}… ({len(self.channels)}) do not match "
                             f"{where} ({list(channels)[:3]}…, {len(channels)})")

    def save(self, path: Path) -> None:
        obj = {"version": NORMALISER_VERSION, "kind": "minmax", "range": [-1, 1], "channels": list(self.channels),
               "min": self.minimum.tolist(), "max": self.maximum.tolist()}
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(obj, indent=1) + "\n")

    @staticmethod
    def load(path: Path) -> "MinMaxNormaliser":
        try:
            obj = json.loads(Path(path).read_text())
            channels, lo, hi = tuple(obj["channels"]), np.array(obj["min"], float), np.array(obj["max"], float)
        except (OSError, json.JSONDecodeError, KeyError) as e:
            raise ValueError(f"{path}: not a normaliser file ({e})") from None
        if not len(channels) == len(lo) == len(hi):
            raise ValueError(f"{path}: channels, min and max differ in length")
        return MinMaxNormaliser(channels, lo, hi)
