"""Recording demonstrations: the scripted operator under 4ch bilateral control, one episode per demonstration,
each with its own style drawn from a per-episode seed, stored as a dataset."""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import asdict
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .. import __version__
from ..control import Gains
from ..data import Episode, from_recording, write_episodes
from ..sim import PHYSICS
from .demonstration import Task, check_reachable, demonstrate, operator_config
from .style import OperatorStyle

NOMINAL_PRESS_N = {"write": 0.6, "wipe": 1.0}


def default_repetitions(task_kind: str, text: str) -> int:
    """The paper's files: 4 B's per 28 s file, 3 ABC's per 60.4 s file, 2 wipes per 60.4 s file."""
    if task_kind == "wipe":
        return 2
    return 4 if len(text) == 1 else 3


def task_sentence(task: Task) -> str:
    return f"write {task.text}" if task.kind == "write" else "wipe the board in three directions"


def condition_of(task: Task) -> dict:
    return {"paper_height_mm": task.paper_height_mm} if task.kind == "write" else {"tilt_deg": task.tilt_deg}


def hand_overrides(rest_s: float | None = None, first_descent_mm_s: float | None = None) -> dict:
    """The collect options as OperatorConfig fields over the task's defaults (None: the default)."""
    return ({} if rest_s is None else {"rest_s": rest_s}) | \
        ({} if first_descent_mm_s is None else {"first_descend_speed_m_s": first_descent_mm_s / 1e3})


def record_episode(task: Task, gains: Gains, rng: np.random.Generator, seed_info: dict,
                   sensor_noise_rad: float = 0.0, direct_teaching: bool = False, dart_force_n: float = 0.0,
                   hand: dict | None = None) -> Episode:
    """hand: OperatorConfig fields over the task's defaults (`rest_s`, `first_descend_speed_m_s`)."""
    style = OperatorStyle.sample(rng, NOMINAL_PRESS_N[task.kind])
    cfg = operator_config(task, **(hand or {}))
    arrays, operator, strokes = demonstrate(task, gains, style, rng, sensor_noise_rad=sensor_noise_rad, cfg=cfg,
                                            mode="direct" if direct_teaching else "bilateral", dart_force_n=dart_force_n)
    meta = {"task_kind": task.kind, "text": task.text if task.kind == "write" else None,
            "repetitions": task.repetitions, "condition": condition_of(task), "seed": seed_info,
            "gains": asdict(gains), "controller_period_s": gains.control_period_s, "style": asdict(style),
            "sensor_noise_rad": sensor_noise_rad, "dart_force_n": dart_force_n, "rest_s": cfg.rest_s,
            "first_descend_speed_m_s": cfg.first_descend_speed_m_s or cfg.descend_speed_m_s,
            "felt_surface_w_m": operator.surface_w,
            "strokes_m": [np.round(s, 6).tolist() for s in strokes], "software": f"bilateral-il {__version__}",
            "physics": PHYSICS,
            "source": "simulator", "robot_type": "touch_3dof_sim",
            "teaching": "direct (follower moved by hand; no leader, action is zero)" if direct_teaching else "4ch bilateral"}
    return from_recording(arrays, task_sentence(task), meta)


MAX_ATTEMPTS = 10
"""With an `accept` check: recordings per demonstration before collect gives up."""


class CollectError(ValueError):
    """A demonstration that could not be recorded as asked; the message names the condition."""


def _demonstration(task: Task, index: int, child: np.random.SeedSequence, seed: int, gains: Gains,
                   sensor_noise_rad: float, direct_teaching: bool, dart_force_n: float, hand: dict | None,
                   accept) -> tuple[Episode, int, float]:
    """Demonstration `index` from its own seed, recorded until `accept` takes it; returns it, the recordings
    rejected and the seconds simulated. A function of its arguments alone: any process records the same episode."""
    rng, sim_s = np.random.default_rng(child), 0.0
    for attempt in range(MAX_ATTEMPTS if accept else 1):
        seed_info = {"seed": seed, "episode": index} | ({"attempt": attempt} if accept else {})
        ep = record_episode(task, gains, rng, seed_info, sensor_noise_rad, direct_teaching, dart_force_n, hand)
        sim_s += ep.duration_s
        why = accept(ep) if accept else None
        if why is None:
            return ep, attempt, sim_s
    raise CollectError(f"{task_sentence(task)} at {condition_of(task)}: no demonstration passed in "
                       f"{MAX_ATTEMPTS} recordings (episode {index}; the last: {why})")


def collect(tasks: list[Task], episodes_per_condition: int, seed: int, gains: Gains, out: Path, force: bool = False,
            sensor_noise_rad: float = 0.0, progress: bool = True, direct_teaching: bool = False,
            dart_force_n: float = 0.0, hand: dict | None = None, accept=None, workers: int = 1):
    """Record episodes_per_condition demonstrations per task condition and write them to the dataset at out.
    `accept(episode) -> str | None` (option): why a recording is no demonstration (None: it is one); a rejected
    one is recorded again, with the next style drawn from the same episode's generator, up to MAX_ATTEMPTS times,
    as an operator repeats a failed demonstration. `workers` > 1 records on that many processes (the same episodes:
    each has its own seed)."""
    for task in tasks:
        check_reachable(task)
    children = np.random.SeedSequence(seed).spawn(len(tasks) * episodes_per_condition)
    jobs = [(task, i, children[i]) for i, task in enumerate(t for t in tasks for _ in range(episodes_per_condition))]
    record = partial(_demonstration, seed=seed, gains=gains, sensor_noise_rad=sensor_noise_rad,
                     direct_teaching=direct_teaching, dart_force_n=dart_force_n, hand=hand, accept=accept)
    episodes, sim_s, rejected, t0 = [], 0.0, 0, time.perf_counter()
    with ExitStack() as stack:
        if workers > 1:
            pool = stack.enter_context(ProcessPoolExecutor(min(workers, len(jobs)),
                                                           mp_context=multiprocessing.get_context("spawn")))
            recorded = pool.map(record, *zip(*jobs))  # in order; each as soon as it and those before are done
        else:
            recorded = (record(*job) for job in jobs)
        bar = stack.enter_context(tqdm(recorded, total=len(jobs), desc="collect", unit="ep", disable=not progress))
        for ep, retries, simulated_s in bar:
            episodes.append(ep)
            sim_s, rejected = sim_s + simulated_s, rejected + retries
            bar.set_postfix(sim_s=f"{sim_s:.0f}", realtime=f"{sim_s / (time.perf_counter() - t0):.0f}x",
                            **({"rejected": rejected} if accept else {}))
    card = {"title": f"{task_sentence(tasks[0])}: bilateral demonstrations (simulated Touch rig)",
            "conditions": ", ".join(f"{k}={v:g}" for t in tasks for k, v in condition_of(t).items()),
            "seed": seed, "gains": asdict(gains), "episodes per condition": episodes_per_condition}
    info = write_episodes(out, episodes, force=force, card=card)
    stats = {"episodes": len(episodes), "simulated_s": sim_s, "wall_s": time.perf_counter() - t0}
    return info, stats | ({"rejected_recordings": rejected} if accept else {})
