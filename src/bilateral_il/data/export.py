"""Export to robomimic-style HDF5 (h5py): data/demo_i/{obs, actions, states}, mask/train and mask/valid, env_args."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import atomic_path
from .episode import Episode, channel_names
from .preprocess import split_episodes


def export_hdf5(episodes: list[Episode], path: Path, seed: int = 0, val_fraction: float = 0.2) -> dict:
    """obs/follower_state (T, 3·joints), actions = the leader state (T, 3·joints), states = [follower, leader]."""
    import h5py  # only this exporter needs it

    train, valid = split_episodes(len(episodes), val_fraction, np.random.default_rng(seed)) if len(episodes) > 1 \
        else ([0], [])
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, ep in enumerate(episodes):
            g = data.create_group(f"demo_{i}")
            g.attrs["num_samples"] = ep.length
            g.attrs["meta"] = json.dumps(ep.meta, sort_keys=True)
            g.create_dataset("obs/follower_state", data=ep.follower.astype(np.float32))
            for key, values in sorted(ep.sim.items()):
                g.create_dataset(f"obs/sim_{key}", data=np.asarray(values))
            g.create_dataset("actions", data=ep.leader.astype(np.float32))
            g.create_dataset("states", data=np.concatenate([ep.follower, ep.leader], axis=1).astype(np.float32))
            total += ep.length
        data.attrs["total"] = total
        first = episodes[0]
        data.attrs["env_args"] = json.dumps({"env_name": "bilateral_il", "type": "bilateral_4ch", "fps": first.fps,
                                             "channels": channel_names(first.n_joints),
                                             "env_kwargs": first.meta.get("condition", {})})
        f.create_dataset("mask/train", data=np.array([f"demo_{i}" for i in train], dtype="S"))
        f.create_dataset("mask/valid", data=np.array([f"demo_{i}" for i in valid], dtype="S"))
    return {"demos": len(episodes), "train": len(train), "valid": len(valid)}
