"""The dataset store: LeRobot v3.0 layout a plain pyarrow reader opens, round trips, appends, crash safety,
clear errors."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bilateral_il.data import DatasetError, Episode, load_dataset, read_info, store, write_episodes


def _episode(T=50, joints=3, fps=1000.0, seed=0, task="write B", sim=True):
    rng = np.random.default_rng(seed)
    sim_channels = {"normal_force": rng.random(T), "phase": rng.integers(0, 8, T), "tip_pos": rng.random((T, 3))} if sim else {}
    return Episode(fps, rng.normal(size=(T, 3 * joints)), rng.normal(size=(T, 3 * joints)), task,
                   {"condition": {"paper_height_mm": 45.0}, "seed": seed}, sim_channels)


def test_layout_and_plain_pyarrow_reader(tmp_path):
    write_episodes(tmp_path / "d", [_episode(seed=1), _episode(T=30, seed=2)])
    info = json.loads((tmp_path / "d/meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 1000
    assert info["features"]["observation.state"]["names"][:3] == ["j1.pos", "j1.vel", "j1.torque"]
    assert info["features"]["action"]["info"]["units"][:3] == ["rad", "rad/s", "N·m"]
    assert info["total_episodes"] == 2 and info["total_frames"] == 80
    table = pq.read_table(tmp_path / "d/data/chunk-000/file-000.parquet")
    assert table.num_rows == 80 and "observation.sim.normal_force" in table.column_names
    assert pq.read_table(tmp_path / "d/meta/episodes/chunk-000/file-000.parquet").num_rows == 2
    assert pq.read_table(tmp_path / "d/meta/tasks.parquet").column("task").to_pylist() == ["write B"]
    stats = json.loads((tmp_path / "d/meta/stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 9
    assert "dataset" in (tmp_path / "d/README.md").read_text()


def test_round_trip_and_append(tmp_path):
    a, b = _episode(seed=1), _episode(seed=2, task="write ABC")
    write_episodes(tmp_path / "d", [a])
    write_episodes(tmp_path / "d", [b])
    eps = load_dataset(tmp_path / "d")
    assert [e.task for e in eps] == ["write B", "write ABC"]
    np.testing.assert_allclose(eps[1].follower, b.follower.astype(np.float32))
    np.testing.assert_array_equal(eps[1].sim["phase"], b.sim["phase"])
    assert eps[0].meta == a.meta
    assert read_info(tmp_path / "d").total_episodes == 2


def test_append_refuses_unlike_episodes(tmp_path):
    write_episodes(tmp_path / "d", [_episode()])
    with pytest.raises(DatasetError, match="fps 1000"):
        write_episodes(tmp_path / "d", [_episode(fps=2000.0)])
    with pytest.raises(DatasetError, match="features differ"):
        write_episodes(tmp_path / "d", [_episode(joints=1)])


def test_crash_mid_write_leaves_the_dataset_as_it_was(tmp_path, monkeypatch):
    write_episodes(tmp_path / "d", [_episode(seed=1)])
    before = (tmp_path / "d/meta/info.json").read_text()

    def crash(path, obj):
        if path.name == "info.json":
            raise KeyboardInterrupt("killed")
        return original(path, obj)
    original = store.write_json
    monkeypatch.setattr(store, "write_json", crash)
    with pytest.raises(KeyboardInterrupt):
        write_episodes(tmp_path / "d", [_episode(seed=2)])
    monkeypatch.setattr(store, "write_json", original)
    assert (tmp_path / "d/meta/info.json").read_text() == before
    assert len(load_dataset(tmp_path / "d")) == 1  # the stray second file is ignored ...
    write_episodes(tmp_path / "d", [_episode(seed=3)])  # ... and replaced by the next write
    eps = load_dataset(tmp_path / "d")
    assert len(eps) == 2 and eps[1].meta["seed"] == 3
    assert not list((tmp_path / "d").rglob("*.tmp"))


def test_truncated_parquet_and_nan_are_named(tmp_path):
    write_episodes(tmp_path / "d", [_episode()])
    data = tmp_path / "d/data/chunk-000/file-000.parquet"
    data.write_bytes(data.read_bytes()[:200])
    with pytest.raises(DatasetError, match="file-000.parquet: unreadable parquet"):
        load_dataset(tmp_path / "d")
    bad = _episode(seed=4)
    bad.leader[7, 4] = np.nan
    with pytest.raises(DatasetError, match=r"new episode 0: action channel j2.vel is nan at frame 7"):
        write_episodes(tmp_path / "e", [bad])
    assert not (tmp_path / "e" / "meta").exists()  # nothing half-written
    # a NaN that reached a file some other way is named when read
    write_episodes(tmp_path / "f", [_episode(seed=4)])
    path = tmp_path / "f/data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    action = table.column("action").combine_chunks()
    values = action.flatten().to_numpy().copy()
    values[7 * 9 + 4] = np.nan
    table = table.set_column(table.column_names.index("action"), "action",
                             pa.FixedSizeListArray.from_arrays(pa.array(values), 9))
    pq.write_table(table, path)
    with pytest.raises(DatasetError, match=r"file-000.parquet: episode 0: action channel j2.vel is nan at frame 7"):
        load_dataset(tmp_path / "f")


def test_required_fps(tmp_path):
    write_episodes(tmp_path / "d", [_episode(fps=2000.0)])
    with pytest.raises(DatasetError, match="fps is 2000, this command needs 1000"):
        load_dataset(tmp_path / "d", require_fps=1000)


def test_not_a_dataset(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x/file.txt").write_text("hello")
    with pytest.raises(DatasetError, match="not a dataset"):
        load_dataset(tmp_path / "x")
    with pytest.raises(DatasetError, match="not a dataset; choose another"):
        write_episodes(tmp_path / "x", [_episode()])


def test_reads_a_lerobot_v3_dataset_with_these_channels(tmp_path):
    """A dataset as LeRobot writes it (no bilateral-il keys, variable-length list columns, several episodes per
    file) loads as long as it carries observation.state and action in the j1.pos, j1.vel, j1.torque layout."""
    root = tmp_path / "lerobot"
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    (root / "data/chunk-000").mkdir(parents=True)
    names = ["j1.pos", "j1.vel", "j1.torque"]
    info = {"codebase_version": "v3.0", "robot_type": "openarm", "total_episodes": 2, "total_frames": 7,
            "total_tasks": 1, "fps": 1000, "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "features": {"observation.state": {"dtype": "float32", "shape": [3], "names": names},
                         "action": {"dtype": "float32", "shape": [3], "names": names}}}
    (root / "meta/info.json").write_text(json.dumps(info))
    rows = [[0.1 * i, 0.0, 0.01 * i] for i in range(7)]
    pq.write_table(pa.table({"observation.state": pa.array(rows, pa.list_(pa.float32())),
                             "action": pa.array(rows, pa.list_(pa.float32())),
                             "episode_index": [0, 0, 0, 1, 1, 1, 1], "index": list(range(7)),
                             "frame_index": [0, 1, 2, 0, 1, 2, 3], "timestamp": [0.0] * 7, "task_index": [0] * 7}),
                   root / "data/chunk-000/file-000.parquet")
    pq.write_table(pa.table({"episode_index": [0, 1], "tasks": [["pick"], ["pick"]], "length": [3, 4],
                             "data/chunk_index": [0, 0], "data/file_index": [0, 0],
                             "dataset_from_index": [0, 3], "dataset_to_index": [3, 7]}),
                   root / "meta/episodes/chunk-000/file-000.parquet")
    eps = load_dataset(root)
    assert [e.length for e in eps] == [3, 4] and eps[1].n_joints == 1 and eps[0].task == "pick"
    np.testing.assert_allclose(eps[1].follower[0], [0.3, 0.0, 0.03], rtol=1e-6)
