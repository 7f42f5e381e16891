"""The dataset store: the LeRobot v3.0 layout, written with pyarrow.

    meta/info.json                               schema, fps, totals, path templates (the commit point)
    meta/stats.json                              per-feature min, max, mean, std, count
    meta/tasks.parquet                           task_index, task
    meta/episodes/chunk-000/file-NNN.parquet     one row per episode: length, offsets, task, our metadata
    data/chunk-000/file-NNN.parquet              one row per frame
    README.md                                    the dataset card

`observation.state` is the follower and `action` the leader, each 3·joints values named j1.pos, j1.vel,
j1.torque, …; simulator ground truth sits under `observation.sim.*`. Each append writes new data and episode
files, then rewrites the small meta files, info.json last: everything goes through temporary files and renames, and
info.json lists the files it covers, so a crash leaves the dataset as it was (stray files are ignored, then
removed by the next write).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..io import atomic_path, write_json
from .episode import SIM_CHANNELS, Episode, channel_names, channel_units

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


class DatasetError(ValueError):
    """A dataset that cannot be read or written as asked; the message names the file and the problem."""


def _vector(width: int) -> pa.DataType:
    return pa.list_(pa.float32(), width)


def features(n_joints: int, sim_keys: list[str]) -> dict:
    names, units = channel_names(n_joints), channel_units(n_joints)
    f = {
        "observation.state": {"dtype": "float32", "shape": [3 * n_joints], "names": names,
                              "info": {"units": units, "arm": "follower"}},
        "action": {"dtype": "float32", "shape": [3 * n_joints], "names": names, "info": {"units": units, "arm": "leader"}},
    }
    for key in sim_keys:
        unit, width = SIM_CHANNELS[key]
        width = n_joints if width == "joints" else width
        dtype = "int64" if key in ("phase", "stroke") else "float32"
        f[f"observation.sim.{key}"] = {"dtype": dtype, "shape": [width or 1], "names": None,
                                       "info": {"unit": unit, "source": "simulator ground truth"}}
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        f[key] = {"dtype": dtype, "shape": [1], "names": None}
    return f


@dataclass
class DatasetInfo:
    root: Path
    info: dict

    @property
    def fps(self) -> float:
        return float(self.info["fps"])

    @property
    def n_joints(self) -> int:
        return self.info["features"]["observation.state"]["shape"][0] // 3

    @property
    def total_episodes(self) -> int:
        return int(self.info["total_episodes"])


def read_info(root: Path) -> DatasetInfo:
    path = Path(root) / "meta" / "info.json"
    if not path.exists():
        raise DatasetError(f"{root}: not a dataset (no meta/info.json)")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: not valid JSON ({e})") from None
    for key in ("fps", "features", "total_episodes"):
        if key not in info:
            raise DatasetError(f"{path}: field {key!r} is missing")
    for key in ("observation.state", "action"):
        if key not in info["features"]:
            raise DatasetError(f"{path}: feature {key!r} is missing (expected follower state and leader action)")
    return DatasetInfo(Path(root), info)


def _episode_table(ep: Episode, episode_index: int, task_index: int, start: int) -> pa.Table:
    T = ep.length
    cols = {
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(ep.follower.astype(np.float32).ravel()), 3 * ep.n_joints),
        "action": pa.FixedSizeListArray.from_arrays(pa.array(ep.leader.astype(np.float32).ravel()), 3 * ep.n_joints),
    }
    for key in sorted(ep.sim):
        values = np.asarray(ep.sim[key])
        if key in ("phase", "stroke"):
            cols[f"observation.sim.{key}"] = pa.array(values.astype(np.int64))
        elif values.ndim == 1:
            cols[f"observation.sim.{key}"] = pa.array(values.astype(np.float32))
        else:
            values = values.reshape(T, -1).astype(np.float32)
            cols[f"observation.sim.{key}"] = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), values.shape[1])
    cols["timestamp"] = pa.array((np.arange(T) / ep.fps).astype(np.float32))
    cols["frame_index"] = pa.array(np.arange(T, dtype=np.int64))
    cols["episode_index"] = pa.array(np.full(T, episode_index, dtype=np.int64))
    cols["index"] = pa.array(np.arange(start, start + T, dtype=np.int64))
    cols["task_index"] = pa.array(np.full(T, task_index, dtype=np.int64))
    return pa.table(cols)


def _stats(tables: list[pa.Table], feature_keys: list[str]) -> dict:
    stats = {}
    for key in feature_keys:
        cols = [t.column(key).combine_chunks() for t in tables if key in t.column_names]
        if not cols:
            continue
        arrays = []
        for c in cols:
            flat = c.flatten() if pa.types.is_fixed_size_list(c.type) else c
            width = c.type.list_size if pa.types.is_fixed_size_list(c.type) else 1
            arrays.append(np.asarray(flat.to_numpy(zero_copy_only=False), float).reshape(-1, width))
        x = np.concatenate(arrays)
        stats[key] = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
                      "std": x.std(0).tolist(), "count": [int(len(x))]}
    return stats


def _write_parquet(path: Path, table: pa.Table) -> None:
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def write_episodes(root: Path, episodes: list[Episode], force: bool = False, card: dict | None = None) -> DatasetInfo:
    """Create the dataset (or, if it exists, append to it) with these episodes; returns the new info."""
    root = Path(root)
    if not episodes:
        raise DatasetError(f"{root}: no episodes to write")
    if force and root.exists():
        shutil.rmtree(root)
    existing = read_info(root) if (root / "meta" / "info.json").exists() else None
    if existing is None and root.exists() and any(root.iterdir()):
        raise DatasetError(f"{root}: folder exists and is not a dataset; choose another --out or pass --force")
    first = episodes[0]
    sim_keys = sorted(first.sim)
    feats = features(first.n_joints, sim_keys)
    for i, ep in enumerate(episodes):
        if ep.fps != first.fps or ep.n_joints != first.n_joints or sorted(ep.sim) != sim_keys:
            raise DatasetError(f"{root}: episodes differ in fps, joints or channels; a dataset holds one kind")
        _check_finite(ep.follower, "observation.state", f"{root}: new episode {i}", ep.n_joints)
        _check_finite(ep.leader, "action", f"{root}: new episode {i}", ep.n_joints)
    if existing is not None:
        if existing.fps != first.fps:
            raise DatasetError(f"{root}/meta/info.json: fps {existing.fps:g}, the new episodes have {first.fps:g}; "
                               "a dataset holds one rate")
        if existing.info["features"] != json.loads(json.dumps(feats)):
            raise DatasetError(f"{root}/meta/info.json: the features differ from the new episodes' "
                               "(joints or ground-truth channels); append only like to like")
    _remove_stray_files(root, existing)

    info = existing.info if existing else {
        "codebase_version": CODEBASE_VERSION, "robot_type": first.meta.get("robot_type", "touch_3dof_sim"),
        "total_episodes": 0, "total_frames": 0, "total_tasks": 0, "chunks_size": 1000, "data_files_size_in_mb": 100,
        "fps": first.fps, "splits": {}, "data_path": DATA_PATH, "video_path": None, "features": feats,
        "bil": {"version": __version__, "files": []},
    }
    tasks = _read_tasks(root) if existing else []
    file_index = len([f for f in info["bil"]["files"] if f.startswith("data/")])
    start_episode, start_frame = info["total_episodes"], info["total_frames"]
    tables, rows = [], []
    frame = start_frame
    for i, ep in enumerate(episodes):
        if ep.task not in tasks:
            tasks.append(ep.task)
        t = _episode_table(ep, start_episode + i, tasks.index(ep.task), frame)
        tables.append(t)
        rows.append({"episode_index": start_episode + i, "tasks": [ep.task], "length": ep.length,
                     "data/chunk_index": 0, "data/file_index": file_index,
                     "dataset_from_index": frame, "dataset_to_index": frame + ep.length,
                     "meta": json.dumps(ep.meta, sort_keys=True)})
        frame += ep.length
    data_rel = DATA_PATH.format(chunk_index=0, file_index=file_index)
    episodes_rel = EPISODES_PATH.format(chunk_index=0, file_index=file_index)
    _write_parquet(root / data_rel, pa.concat_tables(tables))
    _write_parquet(root / episodes_rel, pa.Table.from_pylist(rows))
    _write_parquet(root / "meta" / "tasks.parquet", pa.table({"task_index": list(range(len(tasks))), "task": tasks}))

    all_tables = [pq.read_table(root / f) for f in info["bil"]["files"] if f.startswith("data/")] + tables
    write_json(root / "meta" / "stats.json", _stats(all_tables, [k for k in feats if k not in ("index",)]))
    info = dict(info, total_episodes=start_episode + len(episodes), total_frames=frame, total_tasks=len(tasks),
                splits={"train": f"0:{start_episode + len(episodes)}"})
    info["bil"] = dict(info["bil"], files=info["bil"]["files"] + [data_rel, episodes_rel])
    _write_card(root, info, tasks, [json.loads(r["meta"]) for r in rows], card or {})
    write_json(root / "meta" / "info.json", info)  # the commit point
    return DatasetInfo(root, info)


def _read_tasks(root: Path) -> list[str]:
    table = pq.read_table(root / "meta" / "tasks.parquet")
    order = np.argsort(table.column("task_index").to_numpy())
    return [table.column("task").to_pylist()[i] for i in order]


def _remove_stray_files(root: Path, existing: DatasetInfo | None) -> None:
    """Parquet files no committed info.json lists are leftovers of an interrupted write."""
    committed = set(existing.info["bil"]["files"]) if existing and "bil" in existing.info else None
    if committed is None:
        return
    for folder in ("data", "meta/episodes"):
        for f in (root / folder).rglob("*.parquet") if (root / folder).exists() else []:
            if str(f.relative_to(root)) not in committed:
                f.unlink()


def _write_card(root: Path, info: dict, tasks: list[str], new_meta: list[dict], card: dict) -> None:
    old = (root / "README.md").read_text() if (root / "README.md").exists() else None
    lines = [f"# {card.get('title', 'Bilateral control demonstrations')}", "",
             f"LeRobot {CODEBASE_VERSION} dataset written by bilateral-il {__version__}: 4-channel bilateral "
             f"teleoperation at {info['fps']:g} Hz. `observation.state` is the follower, `action` the leader, each "
             f"{info['features']['observation.state']['shape'][0]} values ({', '.join(info['features']['observation.state']['names'][:3])}, …; "
             "rad, rad/s, N·m; τ is the reaction-force observer's estimate of the torque the arm exerts on its "
             "surroundings). `observation.sim.*` holds the simulator's ground truth.", "",
             f"- episodes: {info['total_episodes']}, frames: {info['total_frames']}",
             f"- tasks: {'; '.join(tasks)}"]
    for key, value in card.items():
        if key != "title":
            lines.append(f"- {key}: {value}")
    section = ["", f"## Episodes {info['total_episodes'] - len(new_meta)}-{info['total_episodes'] - 1}", ""]
    section += [f"- {i}: " + ", ".join(f"{k}={v}" for k, v in sorted(m.items()) if k in
                                     ("condition", "seed", "gains", "source"))
                for i, m in enumerate(new_meta, info["total_episodes"] - len(new_meta))]
    history = old.split("\n## Episodes", 1)[1] if old and "\n## Episodes" in old else ""
    text = "\n".join(lines) + ("\n\n## Episodes" + history.rstrip("\n") if history else "") + "\n".join(section) + "\n"
    with atomic_path(root / "README.md") as tmp:
        tmp.write_text(text)


def _read_parquet(path: Path) -> pa.Table:
    if not path.exists():
        raise DatasetError(f"{path}: listed in meta/info.json but missing")
    try:
        return pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise DatasetError(f"{path}: unreadable parquet ({str(e).splitlines()[0]}); the file is truncated or corrupt") from None


def _column(table: pa.Table, key: str, path: Path, width: int | None) -> np.ndarray:
    if key not in table.column_names:
        raise DatasetError(f"{path}: column {key!r} is missing")
    col = table.column(key).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        values = np.asarray(col.flatten().to_numpy(zero_copy_only=False), float)
        return values.reshape(len(col), -1)
    values = np.asarray(col.to_numpy(zero_copy_only=False))
    return values if width is None else values.reshape(len(col), width)


def _check_finite(x: np.ndarray, name: str, where: str, n_joints: int) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        t, c = np.argwhere(bad)[0]
        raise DatasetError(f"{where}: {name} channel {channel_names(n_joints)[c]} is {x[t, c]} at frame {t}; "
                           "expected finite values")


def load_dataset(root: Path, require_fps: float | None = None) -> list[Episode]:
    """All episodes of a dataset written by us or by LeRobot v3.0 with these channels."""
    ds = read_info(root)
    root = Path(root)
    if require_fps is not None and ds.fps != require_fps:
        raise DatasetError(f"{root}/meta/info.json: fps is {ds.fps:g}, this command needs {require_fps:g}")
    episode_files = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    if "bil" in ds.info:
        episode_files = [root / f for f in ds.info["bil"]["files"] if f.startswith("meta/episodes/")]
    rows = []
    for f in episode_files:
        rows += _read_parquet(f).to_pylist()
    rows = [r for r in rows if r["episode_index"] < ds.total_episodes]
    if len(rows) != ds.total_episodes:
        raise DatasetError(f"{root}/meta/info.json: total_episodes is {ds.total_episodes}, the episode metadata "
                           f"lists {len(rows)}")
    width = 3 * ds.n_joints
    cache: dict[tuple[int, int], pa.Table] = {}
    episodes = []
    for r in sorted(rows, key=lambda r: r["episode_index"]):
        key = (r["data/chunk_index"], r["data/file_index"])
        path = root / DATA_PATH.format(chunk_index=key[0], file_index=key[1])
        if key not in cache:
            cache[key] = _read_parquet(path)
        table = cache[key]
        index = _column(table, "index", path, None)
        lo, hi = np.searchsorted(index, [r["dataset_from_index"], r["dataset_to_index"]])
        part = table.slice(lo, hi - lo)
        if part.num_rows != r["length"]:
            raise DatasetError(f"{path}: episode {r['episode_index']} has {part.num_rows} frames, its metadata says "
                               f"{r['length']}")
        follower = _column(part, "observation.state", path, width)
        leader = _column(part, "action", path, width)
        for name, x in (("observation.state", follower), ("action", leader)):
            if x.shape[1] != width:
                raise DatasetError(f"{path}: {name} has {x.shape[1]} values per frame, meta/info.json says {width}")
            _check_finite(x, name, f"{path}: episode {r['episode_index']}", ds.n_joints)
        sim = {k.split(".", 2)[2]: _column(part, k, path, None) for k in part.column_names
               if k.startswith("observation.sim.")}
        sim = {k: (v[:, 0] if v.ndim == 2 and v.shape[1] == 1 else v) for k, v in sim.items()}
        meta = json.loads(r["meta"]) if r.get("meta") else {}
        task = (r.get("tasks") or [""])[0]
        episodes.append(Episode(ds.fps, follower, leader, task, meta, sim))
    return episodes
