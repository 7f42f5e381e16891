"""DAgger for the upper layer: the alignment and labels by hand, the labelled tensors, and `bil dagger` on a tiny
run (rounds recorded, the upper layer fine-tuned on its rollouts, resume, bad input)."""

import json

import numpy as np
import pytest

from bilateral_il.cli import main
from bilateral_il.evaluation.dagger import align, relabel
from bilateral_il.models import make_scheme
from bilateral_il.training.data import concatenated, labelled_tensors, model_tensors


def test_alignment_is_monotone_and_minimal():
    demo = np.arange(5.0)[:, None]
    p, cost = align(np.array([[0.0], [0.0], [2.0], [4.0]]), demo)
    assert p.tolist() == [0, 0, 2, 4] and cost == 0.0
    # 3 then 1: going back is not allowed; (2, 2) costs 1 + 1, less than (1, 1) or (3, 3) at 4
    p, cost = align(np.array([[3.0], [1.0]]), demo)
    assert p.tolist() == [2, 2] and cost == pytest.approx(1.0)


@pytest.mark.parametrize("label, expected", [("clock", [2, 4, 6]), ("progress", [2, 2, 7]), ("ahead", [2, 4, 7])])
def test_labels_from_the_clock_or_the_aligned_point(label, expected):
    """A follower that stalls for one refresh (at k = 1 it is where the demonstration was at step 0), then runs
    ahead (at k = 2 it is where the demonstration is at step 6, the clock says 4); labels held at the end (7)."""
    demo = np.zeros((8, 6))
    demo[:, 0] = np.arange(8.0)  # joint 1's angle ramps: angle = step index
    visited = np.zeros((3, 3))
    visited[:, 0] = [0.0, 0.0, 6.0]
    future, fit = relabel(visited, [demo + 100, demo], grid=2, horizons=1, label=label)
    assert fit["demo"] == 1  # the closer demonstration
    assert future[:, 0, 0].tolist() == expected
    assert fit["final_lag_s"] == pytest.approx(2 * 0.02)  # two model steps ahead of the clock


def test_labels_hold_the_demonstration_s_end():
    demo = np.zeros((4, 6))
    demo[:, 0] = np.arange(4.0)
    visited = np.zeros((3, 3))
    visited[:, 0] = [0.0, 2.0, 3.0]
    future, _ = relabel(visited, [demo], grid=2, horizons=2, label="clock")
    assert future[:, :, 0].tolist() == [[2, 3], [3, 3], [3, 3]]


def test_labelled_tensors_take_the_given_targets_and_join_padded():
    scheme = make_scheme("upper2", 1)  # θ_f(t) → θ_f(t+10 … t+40): four horizons of one channel
    x = np.zeros((3, 6))
    x[:, 0] = [1, 2, 3]
    future = np.zeros((3, 4, 6))
    future[:, :, 0] = [[10, 20, 30, 40], [11, 21, 31, 41], [12, 22, 32, 42]]
    t = labelled_tensors([(x, future)], scheme)
    assert t["inputs"][0, :, 0].tolist() == [1, 2, 3]
    assert t["targets"][0, 1].tolist() == [11, 21, 31, 41]
    assert t["valid"].all()
    demo = model_tensors([np.tile(np.arange(5.0)[:, None], (1, 6)).astype(np.float32)], scheme, 1)
    both = concatenated(demo, t)
    assert both["inputs"].shape == (2, 5, 1)
    assert not both["valid"][1, 3:].any() and both["valid"][1, :3].all()


@pytest.fixture(scope="module")
def upper_ar1_run(small_write_dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "p1"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--upper-epochs", "2", "--upper-ar", "1", "--checkpoint-every", "1",
                 "--out", str(run), "--quiet"]) == 0
    return run


def test_dagger_fine_tunes_the_upper_layer_on_its_rollouts_and_resumes(upper_ar1_run, capsys):
    lower_before = (upper_ar1_run / "lower" / "last.pt").read_bytes()
    assert main(["dagger", str(upper_ar1_run), "--rounds", "1", "--rollouts", "1", "--epochs", "2", "--quiet"]) == 0
    log = json.loads((upper_ar1_run / "upper" / "dagger" / "rounds.json").read_text())
    assert log["base_epochs"] == 2 and len(log["rounds"]) == 1
    first = log["rounds"][0]
    assert first["rollouts"] == 2 and first["labelled_sequences"] == 2  # one per trained height (40, 50 mm)
    assert first["epochs"] == 4 and 0.0 <= first["success"] <= 1.0
    metrics = json.loads((upper_ar1_run / "upper" / "metrics.json").read_text())
    assert metrics["epochs_trained"] == 4 and metrics["labelled_sequences"] == 2
    with np.load(upper_ar1_run / "upper" / "dagger" / "round-0.npz") as z:
        visited, future = z["visited_0"], z["future_0"]
    assert visited.shape[1] == 18 and future.shape == (len(visited), 1, 18)
    assert (upper_ar1_run / "lower" / "last.pt").read_bytes() == lower_before  # the lower layer is not touched
    # asking for the same rounds again does nothing; one more round adds one
    assert main(["dagger", str(upper_ar1_run), "--rounds", "1", "--rollouts", "1", "--epochs", "2", "--quiet"]) == 0
    assert len(json.loads((upper_ar1_run / "upper" / "dagger" / "rounds.json").read_text())["rounds"]) == 1
    assert main(["dagger", str(upper_ar1_run), "--rounds", "2", "--rollouts", "1", "--epochs", "2", "--quiet"]) == 0
    log = json.loads((upper_ar1_run / "upper" / "dagger" / "rounds.json").read_text())
    assert [r["epochs"] for r in log["rounds"]] == [4, 6] and log["rounds"][1]["labelled_sequences"] == 4
    capsys.readouterr()
    assert main(["dagger", str(upper_ar1_run), "--rounds", "3", "--label", "progress", "--quiet"]) == 2
    assert "would mix with them" in capsys.readouterr().err


def test_dagger_refuses_what_it_cannot_refine(small_write_dataset, tmp_path, capsys):
    flat = tmp_path / "lstm"
    assert main(["train", "--data", str(small_write_dataset), "--model", "lstm", "--scheme", "f2fl", "--epochs", "1",
                 "--hidden", "4", "--out", str(flat), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["dagger", str(flat)]) == 2
    assert "not a Proposed I or II run" in capsys.readouterr().err
    ar5 = tmp_path / "ar5"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--upper-epochs", "1", "--upper-ar", "5", "--out", str(ar5), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["dagger", str(ar5)]) == 2
    assert "--upper-ar 1" in capsys.readouterr().err
    assert main(["dagger", str(tmp_path / "nothing")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["dagger", str(ar5), "--rounds", "0"]) == 2
    assert "--rounds must be >= 1" in capsys.readouterr().err
