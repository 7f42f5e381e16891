"""Decimation with every phase kept, the min–max normaliser, the episode split, and the importers."""

from pathlib import Path

import numpy as np
import pytest

from bilateral_il.data import Episode, load_dataset, write_episodes
from bilateral_il.data.importers import import_csv, import_tue_mat, pseudo_derivative
from bilateral_il.data.preprocess import MinMaxNormaliser, decimate, decimation_factor, split_episodes

TUE = Path(__file__).resolve().parents[1] / "fixtures" / "tue-1dof-bilateral"  # a copy of ../shared/data (MIT)


def test_decimation_keeps_all_twenty_phases():
    T = 1000
    x = np.arange(T, dtype=float)[:, None].repeat(18, axis=1)
    seqs = decimate(Episode(1000.0, x[:, :9], x[:, 9:], "t"))
    assert len(seqs) == 20 and all(s.shape == (50, 18) for s in seqs)
    np.testing.assert_array_equal(seqs[3][:3, 0], [3, 23, 43])  # phase 3 takes samples 3, 23, 43, ...
    assert decimation_factor(2000.0) == 40
    with pytest.raises(ValueError, match="cannot be decimated"):
        decimation_factor(1500.0 / 7)


def test_normaliser_fit_save_load_and_channel_check(tmp_path):
    seqs = [np.array([[0.0, 1.0, 5.0] * 2, [2.0, 3.0, 5.0] * 2])]
    n = MinMaxNormaliser.fit(seqs, n_joints=1)
    y = n.normalise(seqs[0])
    np.testing.assert_allclose(y[:, 0], [-1, 1])
    np.testing.assert_allclose(y[:, 2], [-1, -1])  # a constant channel: guarded, no division by zero
    np.testing.assert_allclose(n.denormalise(y)[:, :2], seqs[0][:, :2])
    n.save(tmp_path / "normaliser.json")
    m = MinMaxNormaliser.load(tmp_path / "normaliser.json")
    assert m.channels == n.channels and m.channels[0] == "follower.j1.pos"
    with pytest.raises(ValueError, match="do not match"):
        m.check_channels(MinMaxNormaliser.fit([np.zeros((2, 18))], 3).channels)


def test_split_is_by_episode():
    train, val = split_episodes(10, 0.2, np.random.default_rng(0))
    assert len(val) == 2 and not set(train) & set(val) and sorted(train + val) == list(range(10))


def test_pseudo_derivative_of_a_ramp():
    theta = np.arange(2000)[:, None] * 1e-3  # 1 rad/s at 1 kHz
    omega = pseudo_derivative(theta, 1000.0)
    assert omega[-1, 0] == pytest.approx(1.0, rel=1e-6)


def test_tue_mat_files_import_and_decimate(tmp_path):
    files = sorted(TUE.glob("*.mat"))
    assert len(files) == 4
    episodes = [import_tue_mat(f) for f in files]
    assert {e.fps for e in episodes} == {2000.0} and {e.n_joints for e in episodes} == {1}
    write_episodes(tmp_path / "tue", episodes)
    loaded = load_dataset(tmp_path / "tue")
    assert loaded[0].fps == 2000.0  # the real rate kept
    seqs = decimate(loaded[0])
    assert len(seqs) == 40 and seqs[0].shape[1] == 6
    rigid = next(e for e in episodes if "rigid" in e.task)
    assert rigid.view("follower", "torque").max() > 0.01  # pushing into the wall: τ_f = −F_e > 0 somewhere


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")


def test_csv_import_with_column_map_and_errors(tmp_path):
    header = ["t", "qs", "ws", "ts", "qm", "wm", "tm"]
    rows = [[k * 0.001, 0.1 * k, 1, 0.2, 0.1 * k, 1, -0.2] for k in range(50)]
    _csv(tmp_path / "log.csv", header, rows)
    cmap = {"time": "t", "follower.j1.pos": "qs", "follower.j1.vel": "ws", "follower.j1.torque": "ts",
            "leader.j1.pos": "qm", "leader.j1.vel": "wm", "leader.j1.torque": "tm"}
    ep = import_csv(tmp_path / "log.csv", n_joints=1, column_map=cmap)
    assert ep.fps == pytest.approx(1000.0) and ep.follower.shape == (50, 3)
    with pytest.raises(ValueError, match="log.csv: missing column 'time_s'"):
        import_csv(tmp_path / "log.csv", n_joints=1)
    rows[7][1] = "nan"
    _csv(tmp_path / "nan.csv", header, rows)
    with pytest.raises(ValueError, match="nan.csv: column 'qs' row 9"):
        import_csv(tmp_path / "nan.csv", n_joints=1, column_map=cmap)


def test_convert_between_normalisers():
    a = MinMaxNormaliser(("x", "y"), np.array([0.0, -1.0]), np.array([2.0, 1.0]))
    b = MinMaxNormaliser(("x", "y"), np.array([1.0, -2.0]), np.array([3.0, 2.0]))
    si = np.array([1.5, 0.5])
    assert np.allclose(a.convert(a.normalise(si), [0, 1], b), b.normalise(si))
    assert np.allclose(a.convert(a.normalise(si)[1:], [1], b), b.normalise(si)[1:])


def test_normalise_a_subset_of_channels_by_their_own_ranges():
    norm = MinMaxNormaliser(("x", "y", "z"), np.array([0.0, -1.0, 10.0]), np.array([2.0, 1.0, 20.0]))
    # hand-computed: y = 0.5 in [-1, 1] -> 0.5; z = 12.5 in [10, 20] -> -0.5
    assert np.allclose(norm.normalise(np.array([0.5, 12.5]), [1, 2]), [0.5, -0.5])
    assert np.allclose(norm.normalise(np.array([[12.5, 0.5]]), [2, 1]), [[-0.5, 0.5]])  # any order, any batch
    assert np.allclose(norm.denormalise(np.array([-0.5]), slice(2, None)), [12.5])
    full = np.array([1.0, 0.5, 12.5])
    assert np.array_equal(norm.normalise(full[1:], slice(1, None)), norm.normalise(full)[1:])  # bitwise
