"""`bil train`, `bil tune` and `bil bench` at tiny sizes, and their bad-input errors."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bilateral_il.cli import main


@pytest.fixture
def data(small_write_dataset):
    return small_write_dataset


def bil(*args):
    return subprocess.run([sys.executable, "-m", "bilateral_il.cli", *args], capture_output=True, text=True)


SIZES = {"lstm": ["--hidden", "16"], "mtrnn": ["--fast", "16", "--slow", "4"], "cwrnn": ["--hidden", "16", "--modules", "4"],
         "fsrnn": ["--hidden", "16"]}


@pytest.mark.parametrize("model, scheme", [("lstm", "f2fl"), ("mtrnn", "f2l"), ("cwrnn", "fl2fl"), ("fsrnn", "f2fl")])
def test_each_core_trains_into_a_run_folder(data, tmp_path, model, scheme, capsys):
    run = tmp_path / "run"
    ar = "1" if scheme == "f2l" else "5"
    assert main(["train", "--data", str(data), "--model", model, "--scheme", scheme, "--ar", ar, "--epochs", "2",
                 "--checkpoint-every", "1", *SIZES[model], "--out", str(run), "--quiet"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["val_loss"] > 0 and metrics["hold_baseline_val_loss"] > 0
    for f in ("config.json", "normaliser.json", "losses.csv", "metrics.json", "loss.png", "checkpoints/epoch-000002.pt"):
        assert (run / f).exists(), f


def test_lower_chunk_chunks_the_lower_layer_alone(data, tmp_path, capsys):
    """--lower-chunk sets the lower layer's truncated-BPTT chunk; the upper layer keeps --chunk (default: whole
    sequences)."""
    common = ["train", "--data", str(data), "--model", "prop1", "--epochs", "1", "--hidden", "4", "--upper-hidden", "4",
              "--quiet"]
    chunk = lambda run, layer: json.loads((run / layer / "config.json").read_text())["train"]["chunk"]  # noqa: E731
    assert main([*common, "--lower-chunk", "100", "--out", str(tmp_path / "a")]) == 0
    assert (chunk(tmp_path / "a", "lower"), chunk(tmp_path / "a", "upper")) == (100, None)
    assert main([*common, "--chunk", "50", "--lower-chunk", "100", "--out", str(tmp_path / "b")]) == 0
    assert (chunk(tmp_path / "b", "lower"), chunk(tmp_path / "b", "upper")) == (100, 50)
    assert main([*common, "--chunk", "50", "--out", str(tmp_path / "c")]) == 0
    assert (chunk(tmp_path / "c", "lower"), chunk(tmp_path / "c", "upper")) == (50, 50)
    capsys.readouterr()


def test_hierarchy_layers_share_a_run_and_a_lower_layer_can_be_reused(data, tmp_path, capsys):
    run = tmp_path / "p2"
    common = ["--data", str(data), "--model", "prop2", "--scheme", "f2fl", "--epochs", "1", "--hidden", "16",
              "--upper-hidden", "16", "--quiet"]
    assert main(["train", *common, "--layer", "upper", "--ar", "5", "--out", str(run)]) == 0
    assert main(["train", *common, "--layer", "lower", "--out", str(run)]) == 0
    manifest = json.loads((run / "config.json").read_text())
    assert manifest["kind"] == "hierarchy" and manifest["model"] == "prop2"
    assert (run / "upper/metrics.json").exists() and (run / "lower/metrics.json").exists()
    lower = json.loads((run / "lower/config.json").read_text())["model"]
    assert lower["goal"] == {"kind": "angles", "period": 10}
    capsys.readouterr()
    other = tmp_path / "p2b"
    assert main(["train", *common, "--out", str(other), "--lower-from", str(run)]) == 0
    assert (other / "lower/metrics.json").read_text() == (run / "lower/metrics.json").read_text()
    assert json.loads((other / "config.json").read_text())["lower_from"] == str(run)
    # experiment 3: a direct-teaching trajectory drives the reused lower layer in place of the upper layer
    teach = tmp_path / "teach"
    assert main(["collect", "--text", "L", "--heights", "45", "--repetitions", "1", "--direct-teaching",
                 "--out", str(teach), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(other), "--heights", "45", "--trials", "1", "--drive-lower-with", str(teach),
                 "--out", str(tmp_path / "e3"), "--quiet"]) == 0
    assert json.loads((tmp_path / "e3/eval_info.json").read_text())["per_condition"]["45"]["trials"] == 1
    flat = tmp_path / "flat"
    assert main(["train", "--data", str(data), "--model", "lstm", "--epochs", "1", "--hidden", "8", "--out", str(flat),
                 "--quiet"]) == 0
    assert main(["eval", str(flat), "--heights", "45", "--drive-lower-with", str(teach), "--out", str(tmp_path / "e4"),
                 "--quiet"]) == 2


def test_per_layer_options_reach_only_their_layer(data, tmp_path, capsys):
    run = tmp_path / "p1"
    assert main(["train", "--data", str(data), "--model", "prop1", "--epochs", "1", "--hidden", "4", "--upper-hidden", "4",
                 "--lower-angle-weight", "10", "--upper-input-noise", "0.2", "--upper-batch-size", "8",
                 "--lower-input-noise", "0.05", "--upper-height-shifts-mm=-12,12", "--upper-height-shift-descent",
                 "--upper-height-shift-plane-mm", "10", "--lower-goal-dip-mm", "8", "--lower-height-shifts-mm=-6,6",
                 "--out", str(run), "--quiet"]) == 0
    capsys.readouterr()
    upper, lower = (json.loads((run / layer / "config.json").read_text())["train"] for layer in ("upper", "lower"))
    assert (upper["angle_weight"], upper["input_noise"], upper["batch_size"]) == (1.0, 0.2, 8)
    assert (lower["angle_weight"], lower["input_noise"], lower["batch_size"]) == (10.0, 0.05, 16)
    assert (upper["height_shifts_mm"], lower["height_shifts_mm"]) == ([-12.0, 12.0], [-6.0, 6.0])
    assert (upper["height_shift_descent"], lower["height_shift_descent"]) == (True, False)
    assert (upper["height_shift_plane_mm"], lower["height_shift_plane_mm"]) == (10.0, 0.0)
    assert (upper["goal_dip_mm"], lower["goal_dip_mm"]) == (0.0, 8.0)
    sequences = {layer: json.loads((run / layer / "metrics.json").read_text())["train_sequences"] for layer in ("upper", "lower")}
    assert sequences["upper"] == sequences["lower"]  # each sequence and its two shifted copies, in each layer


def test_upper_goal_error_script(data, tmp_path):
    run = tmp_path / "p1"
    assert main(["train", "--data", str(data), "--model", "prop1", "--epochs", "1", "--hidden", "4", "--upper-hidden", "4",
                 "--out", str(run), "--quiet"]) == 0
    script = Path(__file__).parents[1] / "scripts" / "upper_goal_error.py"
    for extra in ([], ["--plane-mm", "5,0"]):  # as recorded, and written 5 mm further along x
        r = subprocess.run([sys.executable, str(script), str(run), str(data), *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.strip().split("\n")
        assert [line.split(" mm:")[0] for line in lines] == ["50", "40"]
        assert all("height RMS" in line and "where the pen touches" in line for line in lines)


def test_closed_loop_goals_script_replays_a_trial(data, tmp_path, capsys):
    run, ev = tmp_path / "p1", tmp_path / "eval"
    assert main(["train", "--data", str(data), "--model", "prop1", "--epochs", "1", "--hidden", "4", "--upper-hidden", "4",
                 "--out", str(run), "--quiet"]) == 0
    assert main(["eval", str(run), "--heights", "45", "--trials", "1", "--out", str(ev), "--quiet"]) == 0
    capsys.readouterr()
    script = Path(__file__).parents[1] / "scripts" / "closed_loop_goals.py"
    r = subprocess.run([sys.executable, str(script), str(ev), "--plot", str(tmp_path / "g.png"), "--trials", "45-trial00",
                        "--demos", str(data)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    trial = next(line for line in r.stdout.split("\n") if line.startswith("45-trial00: "))
    assert float(trial.split("within ")[1].split(" ")[0]) < 1e-2  # the replay gives back the recorded commands
    assert (tmp_path / "g.png").exists()
    assert re.search(r"50 mm, \d+ demonstrations of .*: the pen \d+\.\d mm on in a period", r.stdout), r.stdout
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True)
    assert r.returncode != 0 and "no eval_info.json" in r.stderr
    pool = script.with_name("pool_evals.py")  # the sums over eval folders, here the same folder twice
    r = subprocess.run([sys.executable, str(pool), str(ev), str(ev)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    passed = int(json.loads((ev / "eval_info.json").read_text())["per_episode"][0]["success"])
    assert f"at 45 ({passed} of 1)" in r.stdout and f"45: {2 * passed} of 2; {2 * passed} of 2 trials" in r.stdout
    r = subprocess.run([sys.executable, str(pool), str(tmp_path)], capture_output=True, text=True)
    assert r.returncode != 0 and "no eval_info.json" in r.stderr


def test_rerun_resumes_and_does_not_retrain(data, tmp_path, capsys):
    run = tmp_path / "r"
    args = ["train", "--data", str(data), "--model", "lstm", "--epochs", "2", "--hidden", "8", "--out", str(run), "--quiet"]
    assert main(args) == 0
    first = (run / "losses.csv").read_text()
    assert main(args) == 0  # nothing left to do: the same history
    assert (run / "losses.csv").read_text() == first
    assert main([*args[:-3], "--epochs", "3", "--out", str(run), "--quiet"]) == 0  # more epochs: resumes at 3
    assert (run / "losses.csv").read_text().startswith(first.rstrip("\n").split("\n")[0])


@pytest.mark.parametrize("args, words", [
    (["--model", "mtrnn", "--scheme", "f2fl"], ["mtrnn", "f2fl", "equal input and output"]),
    (["--model", "lstm", "--ar", "0"], ["--ar 0", ">= 1"]),
    (["--model", "lstm", "--scheme", "f2l", "--ar", "5"], ["f2l", "--ar must be 1"]),
    (["--model", "lstm", "--layer", "upper"], ["--layer", "prop1 and prop2"]),
    (["--model", "prop1", "--scheme", "f2l"], ["F2FL or FL2FL"]),
    (["--model", "lstm", "--modules", "4"], ["--modules", "does not apply"]),
    (["--model", "prop1", "--upper-input-noise", "-0.1"], ["--upper-input-noise -0.1", ">= 0"]),
    (["--model", "prop1", "--lower-input-noise", "-0.1"], ["--lower-input-noise -0.1", ">= 0"]),
    (["--model", "prop1", "--lower-goal-dip-mm", "-2"], ["--lower-goal-dip-mm -2", ">= 0 mm"]),
    (["--model", "prop1", "--lower-goal-dip-mm", "2", "--lower-goal-landing-dip-periods", "1"],
     ["--lower-goal-landing-dip-periods", "choose one"]),
    (["--model", "prop1", "--lower-goal-landing-dip-periods", "-1"], ["--lower-goal-landing-dip-periods -1", ">= 0"]),
    (["--model", "prop1", "--upper-ensemble", "0"], ["--upper-ensemble 0", "integer >= 1"]),
    (["--model", "lstm", "--upper-ensemble", "2"], ["--upper-ensemble", "prop1 and prop2"]),
    (["--model", "prop1", "--layer", "lower", "--upper-ensemble", "2"], ["--upper-ensemble", "--layer upper"]),
    (["--model", "prop1", "--layer", "upper", "--lower-ensemble", "2"], ["--lower-ensemble", "--layer lower"]),
    (["--model", "lstm", "--lower-ensemble", "2"], ["--lower-ensemble", "prop1 and prop2"]),
    (["--model", "prop1", "--upper-time-warps", "0.8,0"], ["--upper-time-warps", "> 0"]),
    (["--model", "prop1", "--upper-height-shifts-mm", "12,up"], ["--upper-height-shifts-mm", "heights in mm"]),
    (["--model", "prop1", "--upper-height-shift-descent"],
     ["--upper-height-shift-descent", "--upper-height-shifts-mm"]),
])
def test_bad_train_input(data, tmp_path, args, words):
    r = bil("train", "--data", str(data), *args, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, r.stderr
    line = r.stderr.strip()
    assert "\n" not in line and all(w in line for w in words), line


def test_dataset_without_the_channels(data, tmp_path):
    broken = tmp_path / "no-action"
    shutil.copytree(data, broken)
    info = json.loads((broken / "meta/info.json").read_text())
    del info["features"]["action"]
    (broken / "meta/info.json").write_text(json.dumps(info))
    r = bil("train", "--data", str(broken), "--model", "lstm", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "feature 'action' is missing" in r.stderr


def test_bench_reports_training_throughput():
    r = bil("bench", "--json")
    out = json.loads(r.stdout)
    assert out["sim_realtime_factor"] > 0
    assert set(out["train_steps_per_s"]) >= {"lstm", "cwrnn", "fsrnn", "mtrnn", "prop1-lower", "prop2-upper"}


def test_trains_on_the_real_tue_recordings(tmp_path, capsys):
    """1 joint at 2 kHz: the sizes come from the data, the decimation factor from the rate (40 phases)."""
    from pathlib import Path
    tue = sorted((Path(__file__).resolve().parent / "fixtures" / "tue-1dof-bilateral").glob("*.mat"))
    assert main(["dataset", "import", *map(str, tue), "--out", str(tmp_path / "tue")]) == 0
    capsys.readouterr()
    assert main(["train", "--data", str(tmp_path / "tue"), "--model", "lstm", "--scheme", "fl2fl", "--ar", "5",
                 "--epochs", "2", "--hidden", "8", "--val-fraction", "0.25", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["train_sequences"] == 3 * 40 and metrics["val_sequences"] == 40
