"""Simulator speed: simulated seconds per wall second of the two-arm bilateral loop with the scripted operator
(physics, 4ch controller with DOB and RFOB, operator, 1 kHz recording)."""

from __future__ import annotations

import time

import numpy as np

from ..control import preset
from ..operator import OperatorStyle, Task, demonstrate

REPEATS = 3


def sim_realtime_factor(seed: int = 0) -> dict:
    """The median over REPEATS demonstrations of B at 45 mm with a randomised operator (about 11 s each)."""
    rng = np.random.default_rng(seed)
    task = Task("write", "B", paper_height_mm=45.0)
    factors, sim_s = [], 0.0
    for _ in range(REPEATS):
        style = OperatorStyle.sample(rng, 0.6)
        t0 = time.perf_counter()
        arrays, _, _ = demonstrate(task, preset("sim"), style, rng)
        wall = time.perf_counter() - t0
        duration = len(arrays["time_s"]) * 1e-3
        factors.append(duration / wall)
        sim_s += duration
    return {"realtime_factor": float(np.median(factors)), "runs": [round(f, 2) for f in factors],
            "simulated_s": round(sim_s, 3), "task": "write B at 45 mm, sim preset, randomised operator"}
