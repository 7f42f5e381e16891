"""Oracle replay: a recorded leader trajectory commands the follower alone (spec §4.2, §10 T4).

`bilateral` sends angle, velocity and torque through the autonomous 4ch follower law; `position` sends angle and
velocity only, with K_f = 0: the contrast between the two, when the paper is not where it was, is the core claim of
bilateral control-based imitation learning.
"""

from __future__ import annotations

import numpy as np

from ..control import Gains
from ..data import Episode
from ..sim import Rig, SceneConfig
from ..sim.recording import Recording

MODES = ("bilateral", "position")
STROKE_PHASE = 4
INK_FORCE_N = 0.05  # the judge's F_ink (tasks.ink); kept equal by a test, tasks is not a runtime dependency


def replay(episode: Episode, scene: SceneConfig, gains: Gains, mode: str = "bilateral") -> dict:
    """Run the follower under the recorded leader state at 1 kHz; returns the recorded arrays."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if episode.fps != 1000 or episode.n_joints != 3:
        raise ValueError(f"replay needs a 1000 Hz, 3-joint episode; this one is {episode.fps:g} Hz, "
                         f"{episode.n_joints} joints")
    rig = Rig(scene, gains.with_(kf=0.0) if mode == "position" else gains, "autonomous")
    rig.reset(episode.view("follower", "pos")[0])
    command = episode.leader.copy()
    if mode == "position":
        command[:, 2::3] = 0.0
    rec = Recording(episode.length)
    cmd = rig.controller.command
    for k in range(episode.length):
        cmd[:] = command[k]
        rig.tick()
        rec.record(rig)
    return rec.arrays()


def contact_figures(arrays: dict, episode: Episode) -> dict:
    """Contact during the demonstration's pen-down time (its stroke phases) and the mean normal force there."""
    if "phase" not in episode.sim or "normal_force" not in episode.sim:
        raise ValueError("the episode has no operator phase and contact force (observation.sim.*): "
                         "replay figures need a simulated demonstration")
    down = np.asarray(episode.sim["phase"]) == STROKE_PHASE
    fn = arrays["normal_force_n"]
    return {"contact_ratio": float(np.mean(fn[down] > INK_FORCE_N)),
            "mean_normal_force_n": float(fn[down].mean()),
            "demo_mean_normal_force_n": float(np.asarray(episode.sim["normal_force"])[down].mean()),
            "max_normal_force_n": float(fn.max()), "pen_down_s": float(down.sum() / episode.fps)}


def shift_sweep(episodes: list[Episode], shifts: list[float], gains: Gains) -> list[dict]:
    """Spec §10 T4 as a table: both modes, each surface shift (mm of paper height, or deg of tilt), averaged over
    the episodes (which must share their task kind)."""
    kinds = {ep.meta.get("task_kind") for ep in episodes}
    if len(kinds) != 1 or kinds - {"write", "wipe"}:
        raise ValueError(f"a sweep needs simulated episodes of one task kind, got {sorted(map(str, kinds))}")
    rows = []
    for mode in MODES:
        for shift in shifts:
            figs = []
            for ep in episodes:
                (key, value), = ep.meta["condition"].items()
                figs.append(contact_figures(replay(ep, SceneConfig(**{key: value + shift}), gains, mode), ep))
            rows.append({"mode": mode, "shift": shift,
                         "contact_ratio_mean": float(np.mean([f["contact_ratio"] for f in figs])),
                         "contact_ratio_min": float(np.min([f["contact_ratio"] for f in figs])),
                         "mean_normal_force_n": float(np.mean([f["mean_normal_force_n"] for f in figs])),
                         "demo_mean_normal_force_n": float(np.mean([f["demo_mean_normal_force_n"] for f in figs])),
                         "episodes": len(figs)})
    return rows
