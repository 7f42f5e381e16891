"""Benchmarks run by `bil bench`: speed of the pipeline's hot paths, measured on one core."""

from __future__ import annotations

import os
from contextlib import contextmanager

from .latency import latency_p99_ms
from .sim import sim_realtime_factor
from .train import train_steps_per_s


@contextmanager
def one_core():
    """Pin this process to one CPU while a benchmark runs (where the OS allows it)."""
    if not hasattr(os, "sched_getaffinity"):
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def run_benchmarks(seed: int = 0) -> dict:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with one_core():
            sim = sim_realtime_factor(seed)
            train = train_steps_per_s(seed)
            latency = latency_p99_ms(seed)
    finally:
        torch.set_num_threads(threads)
    return {"sim_realtime_factor": sim["realtime_factor"], "train_steps_per_s": train, **latency, "sim": sim,
            "train": {"batch": 64, "ar": 20, "steps": 100, "sizes": "paper experiment 2 (spec-models §6)"}}
