"""What a dataset holds, in numbers: episodes, conditions, durations and channel ranges."""

from __future__ import annotations

from collections import Counter

import numpy as np

from .episode import Episode, channel_names


def dataset_summary(episodes: list[Episode]) -> dict:
    first = episodes[0]
    names = channel_names(first.n_joints)
    follower = np.concatenate([e.follower for e in episodes])
    leader = np.concatenate([e.leader for e in episodes])
    conditions = Counter(" ".join(f"{k}={v:g}" for k, v in e.meta.get("condition", {}).items()) or "-" for e in episodes)
    durations = [e.duration_s for e in episodes]
    return {
        "episodes": len(episodes), "fps": first.fps, "joints": first.n_joints,
        "tasks": sorted({e.task for e in episodes}), "conditions": dict(sorted(conditions.items())),
        "duration_s": {"total": float(sum(durations)), "min": float(min(durations)), "max": float(max(durations))},
        "channels": {f"{arm}.{n}": [float(x[:, i].min()), float(x[:, i].max())]
                     for arm, x in (("follower", follower), ("leader", leader)) for i, n in enumerate(names)},
        "ground_truth": sorted(first.sim),
    }
