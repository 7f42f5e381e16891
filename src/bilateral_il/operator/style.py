"""How one demonstration differs from the next: the operator's speed, letter size, start point, press force and
hand noise (spec-bilateral-sim §7.3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OperatorStyle:
    speed_scale: float = 1.0
    """Multiplies every stroke and transit speed (spec §7.3: ±20 %)."""
    letter_scale: float = 1.0
    """Multiplies the letter size (±10 %)."""
    start_offset_m: tuple[float, float] = (0.0, 0.0)
    """Shift of the whole pattern on the surface, (u, v) [m] (±3 mm)."""
    press_force_n: float | None = None
    """Press force feed-forward [N]; None takes the task's nominal (±20 %)."""
    path_noise_m: float = 0.0
    """Standard deviation of low-pass (< 2 Hz) noise on the hand's reference [m] (0.5 mm)."""
    tremor_m: float = 0.0
    """Amplitude of an 8-12 Hz tremor on the hand's reference [m] (0.1 mm)."""
    tremor_hz: float = 10.0
    """Tremor frequency [Hz]."""

    def __post_init__(self):
        if not 0.3 <= self.speed_scale <= 3.0:
            raise ValueError(f"speed_scale {self.speed_scale} is out of range 0.3-3")
        if not 0.5 <= self.letter_scale <= 2.0:
            raise ValueError(f"letter_scale {self.letter_scale} is out of range 0.5-2")
        if self.press_force_n is not None and not 0.05 <= self.press_force_n <= 3.0:
            raise ValueError(f"press_force_n {self.press_force_n} N is out of range 0.05-3 N")

    @staticmethod
    def sample(rng: np.random.Generator, nominal_press_n: float) -> "OperatorStyle":
        """A person's variation between demonstrations (spec §7.3)."""
        return OperatorStyle(
            speed_scale=float(rng.uniform(0.8, 1.2)),
            letter_scale=float(rng.uniform(0.9, 1.1)),
            start_offset_m=tuple(float(x) for x in rng.uniform(-0.003, 0.003, size=2)),
            press_force_n=float(nominal_press_n * rng.uniform(0.8, 1.2)),
            path_noise_m=0.0005,
            tremor_m=0.0001,
            tremor_hz=float(rng.uniform(8.0, 12.0)),
        )

    def hand_noise(self, rng: np.random.Generator | None, steps: int, dt_s: float) -> np.ndarray | None:
        """(steps, 2) tangential offsets [m]: low-pass Gaussian noise plus tremor; None when both are off."""
        if self.path_noise_m <= 0 and self.tremor_m <= 0:
            return None
        if rng is None:
            raise ValueError("hand noise needs an rng")
        t = np.arange(steps) * dt_s
        noise = np.zeros((steps, 2))
        if self.path_noise_m > 0:
            white = rng.standard_normal((steps, 2))
            spectrum = np.fft.rfft(white, axis=0)
            spectrum[np.fft.rfftfreq(steps, dt_s) > 2.0] = 0.0  # keep < 2 Hz
            low = np.fft.irfft(spectrum, n=steps, axis=0)
            low /= max(low.std(), 1e-12)
            noise += self.path_noise_m * low
        if self.tremor_m > 0:
            phase = rng.uniform(0, 2 * np.pi, size=2)
            noise += self.tremor_m * np.sin(2 * np.pi * self.tremor_hz * t[:, None] + phase)
        return noise
