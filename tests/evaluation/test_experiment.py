"""`bil experiment` end to end on a tiny preset: collect → train every core method → eval → report; a second call
resumes (nothing retrained) and a different request in the same folder is refused."""

import json
import os
from pathlib import Path

import pytest

from bilateral_il.cli import main
from bilateral_il.evaluation.experiment import (EXPERIMENTS, NAME_MAX, PRESETS, Preset, _hierarchy_claims, _label,
                                               _machine, _path_name, preset_of, recipe_settings, run_experiment,
                                               selected_checkpoints)
from bilateral_il.evaluation.recipes import FOUND_RECIPE, ExperimentError, recipe
from bilateral_il.evaluation.evaluate import TRIAL_MARGIN_TEXTS
from bilateral_il.tasks import JUDGE_VERSION
from bilateral_il.training.runs import RunError

TINY = Preset(episodes_per_condition=1, letters=1, epochs=2, upper_epochs=3, checkpoint_every=1, trials=1,
              selection=1, size_scale=0.05, methods="core", tune_trials=2)


def test_selection_is_e_med_and_its_window():
    history = [{"epoch": e, "val_loss": abs(e - 60) + 1.0} for e in range(10, 101, 10)]
    assert selected_checkpoints(history, 10, 1) == [60]
    assert selected_checkpoints(history, 10, 5) == [40, 50, 60, 70, 80]  # Δ = a tenth of the run
    history = [{"epoch": e, "val_loss": 1.0 / e} for e in range(10, 101, 10)]  # best at the end: the window fits
    assert selected_checkpoints(history, 10, 5) == [60, 70, 80, 90, 100]


def test_method_keys_follow_the_papers_tables():
    assert [m.key for m in EXPERIMENTS["write-b"].methods("core")] == ["prop1-f2fl", "lstm-f2fl-ar1", "lstm-f2fl-ar20",
                                                                      "cwrnn-f2fl"]
    keys = [m.key for m in EXPERIMENTS["write-b"].methods("all")]
    assert {"lstm-f2fl-ar1", "lstm-f2fl-ar5", "lstm-f2fl-ar20", "mtrnn-f2l", "mtrnn-fl2fl", "prop2-fl2fl"} <= set(keys)
    assert len(keys) == len(set(keys))
    assert "lstm-f2fl" in [m.key for m in EXPERIMENTS["write-abc"].methods("all")]
    assert [m.key for m in EXPERIMENTS["write-xyz"].methods("all")] == ["prop2-f2fl"]
    assert PRESETS["quick"].methods == "core" and PRESETS["paper"].selection == 5


def test_write_b_end_to_end_and_resume(tmp_path):
    out = tmp_path / "exp"
    first = run_experiment("write-b", TINY, out, seed=3, progress=False)
    results = json.loads((out / "results.json").read_text())
    found = f"prop1-f2fl+{FOUND_RECIPE}"  # the hierarchy also under the best recipe found, and with the goal floor
    lag, force = f"{found}+goal-floor+horizontal-lag", f"{found}+goal-floor+tangential-force"
    assert set(results["methods"]) == {"prop1-f2fl", "lstm-f2fl-ar1", "lstm-f2fl-ar20", "cwrnn-f2fl", found, lag, force}
    for key, m in results["methods"].items():
        assert set(m["success_rate"]) == {"20", "35", "45", "60", "70"}, key
        assert all(0.0 <= r <= 1.0 for r in m["success_rate"].values())
        run = found if key in (lag, force) else key  # run time only: the recipe's run, evaluated again
        assert m["train_seconds"] > 0 and (out / "runs" / run / "config.json").exists()
        assert m["run_dir"] == str(out / "runs" / run)
    for key, lag_ms, scale in ((lag, 40.0, 1.0), (force, 0.0, 0.85)):
        info = json.loads((out / "eval" / key / "eval_info.json").read_text())
        assert (info["goal_floor_mm"], info["horizontal_lag_ms"], info["tangential_force_scale"]) == (0.5, lag_ms, scale)
        assert info["run"] == str(out / "runs" / found)
    settings = results["methods"][found]["settings"]  # the later parts of a combination win (upper-angle-noise ...)
    assert (settings["upper_input_noise"], settings["upper_velocity_noise"], settings["upper_torque_noise"]) == \
        (0.05, 0.2, 0.2)
    assert settings["upper_height_shifts_mm"] == [-12.0, -6.0, 6.0, 12.0]
    assert settings["upper_height_shift_descent"] is True and settings["upper_height_shift_plane_mm"] == 10.0
    assert results["methods"][found]["settings"]["lower_input_noise"] == 0.2
    assert results["methods"][found]["settings"]["upper_ensemble"] == 4
    layers = json.loads((out / "runs" / found / "config.json").read_text())["layers"]
    assert layers["upper"][1:] == ["upper-seed4", "upper-seed5", "upper-seed6"]
    assert layers["lower"] == ["lower", "lower-seed4"]
    assert results["methods"][found]["data"] == str(out / "data-dart0-x1-rest2.5")  # demonstrations that rest longer
    assert results["conditions"]["held_out"] == ["60", "35"]
    report = (out / "report.md").read_text()
    assert "| prop1-f2fl |" in report and "35 mm*" in report and f"judge version {JUDGE_VERSION}" in report
    assert "| prop1-f2fl+R+goal-floor+tangential-force |" in report
    assert f"`{FOUND_RECIPE}`" in report  # the legend spells R out
    assert "## Autoregressive number" in report and "AR 20 " in report
    sizes = results["methods"][found]["letter_size"]  # the scale error the judge bounds, where it fitted letters
    assert all(0.0 < v for v in sizes.values()) and "median size against the template's" in report
    assert "## The hierarchies against MTRNN and CW-RNN" in report and "Training time against cwrnn-f2fl" in report
    assert any(p.name.startswith("ink-prop1-f2fl-") for p in (out / "figures").iterdir())
    assert any(p.name.startswith("ink-prop1-f2fl+R+goal-floor+tangential-force-") for p in (out / "figures").iterdir())
    assert (out / "figures" / "loss-prop1-f2fl-upper.png").exists()
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("last.pt")}
    second = run_experiment("write-b", TINY, out, seed=3, progress=False)  # resumes: nothing trained again
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("last.pt")} == mtimes
    assert {k: m["success_rate"] for k, m in second["methods"].items()} == \
        {k: m["success_rate"] for k, m in first["methods"].items()}
    info_path = out / "eval" / "prop1-f2fl" / "eval_info.json"  # judged by an older judge: judged again, not run
    info = json.loads(info_path.read_text())
    older = {k: v for k, v in info.items() if k != "judge_version"}
    older["per_episode"] = [e | {"success": not e["success"]} for e in info["per_episode"]]
    info_path.write_text(json.dumps(older))
    traces = {p: p.stat().st_mtime_ns for p in (out / "eval").rglob("*.parquet")}
    third = run_experiment("write-b", TINY, out, seed=3, progress=False)
    assert third["methods"]["prop1-f2fl"]["success_rate"] == first["methods"]["prop1-f2fl"]["success_rate"]
    assert json.loads(info_path.read_text())["judge_version"] == JUDGE_VERSION
    assert {p: p.stat().st_mtime_ns for p in (out / "eval").rglob("*.parquet")} == traces
    assert main(["experiment", "write-b", "--preset", "quick", "--out", str(out), "--quiet"]) == 2  # another request


def test_a_name_too_long_for_the_file_system_keeps_its_start_and_a_hash(tmp_path):
    assert _path_name("prop1-f2fl+R", ".png") == "prop1-f2fl+R.png"
    long_a = "ink-prop1-f2fl+" + FOUND_RECIPE + "+passing-demos+goal-floor+horizontal-lag-20"  # 255 with .png
    long_b = long_a.replace("-20", "-35")
    a, b = _path_name(long_a, ".png"), _path_name(long_b, ".png")
    assert len(a) == NAME_MAX and a.endswith(".png") and a.startswith(long_a[:200])
    assert a != b and a == _path_name(long_a, ".png")  # apart, and the same name on every call
    (tmp_path / _path_name("x" * 1000)).mkdir()  # the file system takes it


def test_experiment_cli_errors(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "mine.txt").write_text("a user's file")
    assert main(["experiment", "write-b", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "not an experiment folder" in capsys.readouterr().err
    assert main(["experiment", "write-b", "--lower-from", str(tmp_path), "--out", str(tmp_path / "y")]) == 2
    assert "applies to write-xyz" in capsys.readouterr().err
    assert main(["experiment", "write-b", "--train-budget-s", "-5", "--out", str(tmp_path / "z")]) == 2
    assert "--train-budget-s -5: expected seconds >= 0" in capsys.readouterr().err
    assert not (tmp_path / "z").exists()


def test_unknown_methods_and_recipes_are_refused_before_any_work(tmp_path, capsys):
    assert main(["experiment", "write-b", "--methods", "gru-f2fl", "--out", str(tmp_path / "a")]) == 2
    assert "'gru-f2fl' is not a method of write-b" in capsys.readouterr().err
    assert main(["experiment", "wipe", "--recipes", "paper,magic", "--out", str(tmp_path / "b")]) == 2
    assert "--recipes 'magic'" in capsys.readouterr().err
    assert main(["experiment", "wipe", "--recipes", "paper,tangential-force", "--out", str(tmp_path / "c")]) == 2
    assert "tangential-force is for writing" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_recipe_settings_scale_a_hierarchys_epochs():
    prop1 = EXPERIMENTS["write-b"].methods("core")[0]  # eight upper layers at 100 of quick's 400 epochs
    eight = recipe_settings(prop1, EXPERIMENTS["write-b"], PRESETS["quick"], recipe("upper-ens8+upper-e25"))
    assert (eight["upper_ensemble"], eight["upper_epochs"]) == (8, 100)
    fitted = recipe_settings(prop1, EXPERIMENTS["write-b"], PRESETS["quick"], recipe("lower-e80+upper-e45"))
    assert (fitted["epochs"], fitted["upper_epochs"]) == (24, 180) and not recipe("lower-e80").run_time_only
    lstm = EXPERIMENTS["write-b"].methods("core")[1]  # a flat model has no lower layer: its epochs stay
    assert recipe_settings(lstm, EXPERIMENTS["write-b"], PRESETS["quick"], recipe("lower-e80"))["epochs"] == 30


def test_a_lower_layer_can_train_on_more_demonstrations_than_its_upper_layer(tmp_path):
    out = tmp_path / "lower-x4"
    run_experiment("write-b", TINY, out, seed=4, progress=False, only=["prop1-f2fl"], recipes=["lower-x4"])
    run = out / "runs" / "prop1-f2fl+lower-x4"
    upper, lower = (json.loads((run / layer / "config.json").read_text()) for layer in ("upper", "lower"))
    assert upper["data"] == str(out / "data") and lower["data"] == str(out / "data-dart0-x4")
    assert len(lower["train_episodes"]) + len(lower["val_episodes"]) == 4 * 3  # 4x one demonstration per height
    assert len(upper["train_episodes"]) + len(upper["val_episodes"]) == 3


def test_tune_then_train_one_method(tmp_path):
    out = tmp_path / "tuned"
    results = run_experiment("write-b", TINY, out, seed=1, progress=False, tune=True, only=["lstm-f2fl-ar1"],
                             recipes=["paper"])
    (m,) = results["methods"].values()
    study = json.loads((out / "runs" / "lstm-f2fl-ar1" / "config.json").read_text())["model"]["core_kwargs"]
    assert (out / "tune" / "lstm-f2fl-ar1" / "study.db").exists()
    assert study["hidden"] == m["settings"]["hidden"] and m["settings"]["hidden"] != 10  # Optuna's, not the preset's


@pytest.mark.slow  # 3 DAgger rounds of 100 epochs; bil dagger itself is tested in test_dagger.py
def test_a_dagger_recipe_refines_the_upper_layer_and_counts_its_rollouts(tmp_path):
    out = tmp_path / "dagger"
    results = run_experiment("write-b", TINY, out, seed=2, progress=False, only=["prop1-f2fl"], recipes=["dagger"])
    (m,) = results["methods"].values()
    run = out / "runs" / "prop1-f2fl+dagger"
    assert m["run_dir"] == str(run)
    log = json.loads((run / "upper" / "dagger" / "rounds.json").read_text())
    assert [r["round"] for r in log["rounds"]] == [1, 2, 3]
    upper = json.loads((run / "upper" / "metrics.json").read_text())
    assert upper["epochs_trained"] == TINY.upper_epochs + 3 * 100
    lower = json.loads((run / "lower" / "metrics.json").read_text())
    rollouts = sum(r["rollout_seconds"] for r in log["rounds"])
    assert m["train_seconds"] == pytest.approx(upper["train_seconds"] + lower["train_seconds"] + rollouts)
    mtimes = {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")}
    run_experiment("write-b", TINY, out, seed=2, progress=False, only=["prop1-f2fl"], recipes=["dagger"])
    assert {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")} == mtimes  # resumed: nothing retrained


def test_upper_select_keeps_the_candidate_whose_rollouts_pass_most(tmp_path, monkeypatch):
    import bilateral_il.evaluation.experiment as experiment
    from bilateral_il.evaluation.select import SELECTION_SEED_OFFSET

    monkeypatch.setattr(experiment, "SELECTION_TRIALS", 1)  # 1 rollout per trained height and candidate
    out = tmp_path / "select"
    results = run_experiment("write-b", TINY, out, seed=2, progress=False, only=["prop1-f2fl"], recipes=["upper-select"])
    (m,) = results["methods"].values()
    run = out / "runs" / "prop1-f2fl+upper-select"
    log = json.loads((run / "selection.json").read_text())
    assert [c["seed"] for c in log["candidates"]] == [2, 3, 4, 5] and all(c["trials"] == 3 for c in log["candidates"])
    best = max(log["candidates"], key=lambda c: (c["successes"], c["letters_ok"], -c["seed"]))
    assert log["kept_seed"] == best["seed"]
    kept = run / "candidates" / f"seed-{best['seed']}" / "upper"
    assert (run / "upper" / "last.pt").read_bytes() == (kept / "last.pt").read_bytes()
    assert json.loads((run / "upper" / "config.json").read_text())["train"]["seed"] == best["seed"]
    for c in log["candidates"]:  # each candidate rolled out with the run's own lower layer, on the selection's trials
        cand = run / "candidates" / f"seed-{c['seed']}"
        assert (cand / "lower" / "last.pt").read_bytes() == (run / "lower" / "last.pt").read_bytes()
        rollouts = json.loads((cand / "select" / "eval_info.json").read_text())["per_episode"]
        assert {e["seed"][0] for e in rollouts} == {2 + SELECTION_SEED_OFFSET}
        assert {e["condition"]["paper_height_mm"] for e in rollouts} == {20.0, 45.0, 70.0}  # trained heights only
        assert {e["checkpoint"] for e in rollouts} == set(m["checkpoints"]) == {log["lower_checkpoint"]}
    lower = json.loads((run / "lower" / "metrics.json").read_text())
    every = sum(c["train_seconds"] + c["rollout_seconds"] for c in log["candidates"])
    assert m["train_seconds"] == pytest.approx(lower["train_seconds"] + every)
    mtimes = {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")}
    run_experiment("write-b", TINY, out, seed=2, progress=False, only=["prop1-f2fl"], recipes=["upper-select"])
    assert {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")} == mtimes  # resumed: nothing retrained


def test_epochs_and_letters_override_the_presets(tmp_path):
    from bilateral_il.data import load_dataset

    out = tmp_path / "epochs"
    results = run_experiment("write-b", TINY, out, seed=1, progress=False, only=["lstm-f2fl-ar1"], recipes=["paper"],
                             epochs=3, letters=2)
    (m,) = results["methods"].values()
    assert m["epochs"]["model"] == {"trained": 3, "planned": 3, "budget_stopped": False} and TINY.epochs != 3
    settings = json.loads((out / "experiment.json").read_text())["preset_settings"]
    assert settings["epochs"] == 3 and settings["letters"] == 2 and TINY.letters == 1
    assert load_dataset(out / "data")[0].meta["repetitions"] == 2  # two B's per demonstration
    command = ("bil experiment write-b --preset custom --seed 1 --methods lstm-f2fl-ar1 --recipes paper --epochs 3 "
               "--letters 2")
    assert results["command"] == command and f"`{command}` on " in (out / "report.md").read_text()


def test_runs_and_layers_train_on_two_processes_as_on_one_and_an_ensemble_counts_every_member(tmp_path):
    import torch

    torch.set_num_threads(1)  # as each worker process does
    # hold+goal-floor+horizontal-lag: run time only, the paper's run; the ensembles' six layers train on both
    # processes, one each
    recipes = ["upper-noise", "paper", "lower-noise+upper-ens4+upper-e75+lower-ens2", "hold+goal-floor+horizontal-lag"]
    kwargs = dict(seed=2, progress=False, only=["prop1-f2fl"], recipes=recipes)
    one = run_experiment("write-b", TINY, tmp_path / "one", **kwargs)
    two = run_experiment("write-b", TINY, tmp_path / "two", workers=2, **kwargs)
    key = "prop1-f2fl+lower-noise+upper-ens4+upper-e75+lower-ens2"
    run = tmp_path / "two" / "runs" / key
    uppers, lowers = (json.loads((run / "config.json").read_text())["layers"][k] for k in ("upper", "lower"))
    assert uppers == ["upper", "upper-seed3", "upper-seed4", "upper-seed5"] and lowers == ["lower", "lower-seed3"]
    m = two["methods"][key]
    assert m["settings"]["upper_ensemble"] == 4 and m["settings"]["upper_epochs"] == 2  # 75 % of the preset's 3
    seconds = [json.loads((run / d / "metrics.json").read_text())["train_seconds"] for d in [*uppers, *lowers]]
    assert m["train_seconds"] == pytest.approx(sum(seconds))
    # an upper-only recipe reuses the paper run's lower layer (listed first, it still trains after that run)
    for where in ("one", "two"):
        paper_lower = tmp_path / where / "runs" / "prop1-f2fl" / "lower" / "last.pt"
        lower = tmp_path / where / "runs" / "prop1-f2fl+upper-noise" / "lower" / "last.pt"
        assert lower.read_bytes() == paper_lower.read_bytes(), where
    run_time_key = "prop1-f2fl+hold+goal-floor+horizontal-lag"
    assert two["methods"][run_time_key]["run_dir"] == str(tmp_path / "two" / "runs" / "prop1-f2fl")
    run_time = json.loads((tmp_path / "two" / "eval" / run_time_key / "eval_info.json").read_text())
    assert (run_time["goal_floor_mm"], run_time["interpolate"], run_time["horizontal_lag_ms"]) == (0.5, False, 40.0)
    timings = json.loads((tmp_path / "one" / "timings.json").read_text())
    assert timings["train prop1-f2fl+upper-noise"] > 0  # labelled by the run trained, in dependency order
    timings = json.loads((tmp_path / "two" / "timings.json").read_text())
    assert "train and eval on 2 processes" in timings and not any(k.startswith(("train p", "eval ")) for k in timings)
    assert timings["report"] > 0 and two["wall_seconds"] == pytest.approx(sum(timings.values()))  # figures counted
    for f in (tmp_path / "one" / "data").rglob("*.parquet"):  # collected on two processes: the same files
        assert f.read_bytes() == (tmp_path / "two" / f.relative_to(tmp_path / "one")).read_bytes(), f
    for k in one["methods"]:  # the same runs and numbers either way
        assert two["methods"][k]["success_rate"] == one["methods"][k]["success_rate"], k
        for last in (tmp_path / "one" / "runs" / k).rglob("last.pt"):
            a = torch.load(last, weights_only=False)["model"]
            b = torch.load(tmp_path / "two" / last.relative_to(tmp_path / "one"), weights_only=False)["model"]
            assert all(torch.equal(a[p], b[p]) for p in a), last
    # killed after the lower layer's process wrote the manifest (it names "upper" alone) and before the members
    # were listed: the resumed experiment lists them again and retrains nothing
    manifest = json.loads((run / "config.json").read_text())
    mtimes = {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")}
    for workers in (2, 1):
        (run / "config.json").write_text(json.dumps(manifest | {"layers": {"upper": "upper", "lower": "lower"}}))
        run_experiment("write-b", TINY, tmp_path / "two", workers=workers, **kwargs)
        assert json.loads((run / "config.json").read_text())["layers"] == {"upper": uppers, "lower": lowers}, workers
        assert {p: p.stat().st_mtime_ns for p in run.rglob("last.pt")} == mtimes
    # an invocation that ends within the stage (here a task's error; a kill alike) keeps the stage's time so far
    (tmp_path / "two" / "timings.json").unlink()
    upper = tmp_path / "two" / "runs" / "prop1-f2fl+upper-noise" / "upper"
    (upper / "metrics.json").unlink()
    config = json.loads((upper / "config.json").read_text())
    (upper / "config.json").write_text(json.dumps(config | {"data": "elsewhere"}))
    with pytest.raises(RunError, match="another model or data"):
        run_experiment("write-b", TINY, tmp_path / "two", workers=2, **kwargs)
    assert json.loads((tmp_path / "two" / "timings.json").read_text())["train and eval on 2 processes"] > 0


def test_a_worker_stops_when_the_experiment_process_is_killed(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    # an experiment's pool, its one worker busy; the experiment process then killed outright (SIGKILL: no clean-up)
    script = (
        "import multiprocessing, os, sys, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from bilateral_il.evaluation.experiment import _worker_init\n"
        "if __name__ == '__main__':\n"
        "    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'), initializer=_worker_init)\n"
        "    print(pool.submit(os.getpid).result(), flush=True)\n"
        "    pool.submit(time.sleep, 120)\n"
        "    time.sleep(120)\n")
    (tmp_path / "experiment.py").write_text(script)
    parent = subprocess.Popen([sys.executable, str(tmp_path / "experiment.py")], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    def alive(pid: int) -> bool:  # a zombie (exited, not yet reaped by whoever adopted it) counts as gone
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except FileNotFoundError:
            return False

    for _ in range(100):  # the worker notices within about a second
        if not alive(worker):
            break
        time.sleep(0.1)
    else:
        os.kill(worker, signal.SIGKILL)
        pytest.fail(f"worker {worker} still runs 10 s after its experiment process was killed")


def test_an_ensemble_runs_at_an_epoch_every_member_reached(tmp_path):
    import torch

    from bilateral_il.evaluation.experiment import _tested_checkpoints

    run = tmp_path / "run"
    for member, last in (("upper", 100), ("upper-seed1", 60), ("lower", 30)):  # the second stopped by its budget
        (run / member).mkdir(parents=True)
        history = [{"epoch": e, "val_loss": 1.0 / e} for e in range(10, last + 1, 10)]
        torch.save({"history": history}, run / member / "last.pt")
    (run / "config.json").write_text(json.dumps({"kind": "hierarchy", "layers": {"upper": ["upper", "upper-seed1"],
                                                                                 "lower": "lower"}}))
    paper = Preset(episodes_per_condition=1, letters=1, epochs=30, upper_epochs=100, checkpoint_every=10, trials=1,
                   selection=5, size_scale=1.0, methods="core")
    assert _tested_checkpoints(run, paper, True) == ("upper", [20, 30, 40, 50, 60])  # member 0 alone: 60 ... 100

    # write-abc's paper preset: four upper members that their 200 s ended at epochs 13, 12, 9 and 11 (a
    # checkpoint every 10 and at the last): none reached 10 with the third, so all run at member 0's first
    run = tmp_path / "abc"
    members = {"upper": 13, "upper-seed1": 12, "upper-seed2": 9, "upper-seed3": 11, "lower": 2}
    for member, last in members.items():
        (run / member).mkdir(parents=True)
        history = [{"epoch": e, "val_loss": 1.0 / e if e % 10 == 0 or e == last else ""} for e in range(1, last + 1)]
        torch.save({"history": history}, run / member / "last.pt")
    (run / "config.json").write_text(json.dumps({"kind": "hierarchy", "layers": {"upper": list(members)[:4],
                                                                                 "lower": "lower"}}))
    assert _tested_checkpoints(run, paper, True) == ("upper", [10])


_PINS = []


def _fragmenting_task(blocks: int = 100_000) -> int:
    """Allocates 200 MB in 2 kB blocks and frees them under one small block that stays alive."""
    held = [bytes(2048) for _ in range(blocks)]
    _PINS.append(bytes(2048))
    del held
    return blocks


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="reads the resident memory from /proc")
def test_a_worker_task_hands_its_freed_memory_back(tmp_path):
    from bilateral_il.evaluation.experiment import _released

    rss_mb = lambda: int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20  # noqa: E731
    before = rss_mb()
    assert _released(_fragmenting_task) == 100_000
    released = rss_mb() - before
    before = rss_mb()
    _fragmenting_task()  # the same without the trim: glibc keeps the 200 MB under the pin
    kept = rss_mb() - before
    _released(lambda: None)
    assert released < 50 < 150 < kept, (released, kept)
    with pytest.raises(ZeroDivisionError):  # a task's error still reaches the scheduler
        _released(lambda: 1 / 0)


def test_write_b_quick_evaluates_10_trials_a_height_and_the_longer_experiments_3():
    trials = {name: preset_of(EXPERIMENTS[name], "quick")[0].trials for name in EXPERIMENTS}
    assert trials == {"write-b": 10, "write-abc": 3, "write-xyz": 3, "wipe": 3} and PRESETS["quick"].trials == 3
    assert preset_of(EXPERIMENTS["write-b"], "standard")[0] == PRESETS["standard"]
    budgets = {name: preset_of(EXPERIMENTS[name], "standard")[0].train_budget_s for name in EXPERIMENTS}
    assert budgets == {"write-b": 300.0, "write-abc": 180.0, "write-xyz": 300.0, "wipe": 300.0}
    assert preset_of(EXPERIMENTS["write-abc"], "paper")[0] == PRESETS["paper"]
    assert preset_of(EXPERIMENTS["write-b"], TINY) == (TINY, "custom")
    with pytest.raises(ExperimentError, match="unknown preset 'fast'"):
        preset_of(EXPERIMENTS["write-b"], "fast")


def test_wiping_keeps_the_papers_demonstrations_and_the_quick_preset_two_letters(tmp_path):
    assert EXPERIMENTS["write-b"].found_recipe == FOUND_RECIPE and EXPERIMENTS["wipe"].found_recipe is None
    assert [t.repetitions for t in EXPERIMENTS["wipe"].tasks(TINY, [0, 10])] == [2, 2]  # the paper's, not letters
    assert main(["experiment", "wipe", "--letters", "6", "--out", str(tmp_path / "w6")]) == 2  # writing only
    assert [t.repetitions for t in EXPERIMENTS["write-b"].tasks(PRESETS["quick"], [20])] == [2]  # two letters
    assert [t.repetitions for t in EXPERIMENTS["write-abc"].tasks(PRESETS["quick"], [20])] == [1]
    assert [t.repetitions for t in EXPERIMENTS["write-abc"].tasks(PRESETS["paper"], [20])] == [3]


@pytest.mark.slow  # about 60 s on a fast machine, 4 min on a slow one; write-b's end to end covers every stage
def test_wipe_runs_the_papers_recipe_alone_at_every_tilt(tmp_path):
    from bilateral_il.data import load_dataset

    results = run_experiment("wipe", TINY, tmp_path / "wipe", seed=1, progress=False, only=["prop1-f2fl"])
    assert set(results["methods"]) == {"prop1-f2fl"}  # the writing recipe is not run on the board
    (m,) = results["methods"].values()
    assert set(m["success_rate"]) == {"0", "5", "10", "15", "20"} and m["settings"]["ar"] == 5
    assert load_dataset(tmp_path / "wipe" / "data")[0].meta["repetitions"] == 2


def test_the_training_time_claim_names_one_hierarchy_once_and_a_range_of_several():
    method = lambda seconds, stopped=False: {  # noqa: E731
        "success_rate": {"70": 0.0}, "train_seconds": seconds, "val_loss": 2.0, "hold_baseline_val_loss": 1.0,
        "epochs": {"model": {"trained": 3 if stopped else 30, "planned": 30, "budget_stopped": stopped}}}
    summary = {"conditions": {"trained": ["70"], "held_out": []},
               "methods": {"prop1-f2fl": method(185.0), "cwrnn-f2fl": method(100.0)}}
    line = next(x for x in _hierarchy_claims(summary) if "Training time" in x)
    assert "the hierarchy 185 s, 1.9x its time" in line and "ran its planned epochs" in line  # 185 / 100, hand-computed
    summary["methods"] |= {"prop2-f2fl": method(40.0), "cwrnn-f2fl": method(400.0, stopped=True)}
    line = next(x for x in _hierarchy_claims(summary) if "Training time" in x)
    assert "the hierarchies 40-185 s, 0.1-0.46x its time" in line and "after 3 of 30 epochs" in line


def test_the_success_claim_reads_the_paper_recipe_and_the_recipes_beyond_it_apart():
    method = lambda rate: {"success_rate": {"70": rate, "60": rate}, "train_seconds": 100.0, "val_loss": 1.0,  # noqa: E731
                           "hold_baseline_val_loss": 1.0, "epochs": {"model": {"trained": 30, "planned": 30,
                                                                              "budget_stopped": False}}}
    summary = {"conditions": {"trained": ["70"], "held_out": ["60"]},
               "methods": {"prop1-f2fl": method(0.0), "cwrnn-f2fl": method(0.0), "mtrnn-f2l": method(0.0),
                           "prop1-f2fl+lower-x4": method(0.5), "lstm-f2fl+lower-x4": method(1.0)}}
    paper, beyond = [x for x in _hierarchy_claims(summary) if "best hierarchy" in x]
    assert "best hierarchy prop1-f2fl 0 %" in paper and "nothing to compare" in paper
    assert "best hierarchy prop1-f2fl+lower-x4 50 %" in beyond and "at least as often" in beyond  # not the LSTM's
    summary["methods"]["cwrnn-f2fl"] = method(0.75)
    beyond = [x for x in _hierarchy_claims(summary) if "best hierarchy" in x][1]
    assert "cwrnn-f2fl 75 %" in beyond and "succeed less often" in beyond
    del summary["methods"]["prop1-f2fl+lower-x4"]
    assert len([x for x in _hierarchy_claims(summary) if "best hierarchy" in x]) == 1  # no line for no recipe


def test_the_report_writes_the_found_recipe_as_r_and_nothing_else():
    assert _label(f"prop1-f2fl+{FOUND_RECIPE}") == "prop1-f2fl+R"
    assert _label(f"prop1-fl2fl+{FOUND_RECIPE}+goal-floor") == "prop1-fl2fl+R+goal-floor"
    assert _label(f"prop1-f2fl+{FOUND_RECIPE}x") == f"prop1-f2fl+{FOUND_RECIPE}x"  # another recipe's name
    assert _label(f"prop1-f2fl+lower-x4+{FOUND_RECIPE.split('+', 1)[1]}") == \
        f"prop1-f2fl+lower-x4+{FOUND_RECIPE.split('+', 1)[1]}"  # a recipe that only ends like it
    assert _label("lstm-f2fl-ar20") == "lstm-f2fl-ar20"


def test_the_machine_names_its_cpu_torch_and_the_kernels_torch_picked():
    import torch  # the same seed gives the same weights only on the same kind of CPU (DEVELOPERS.md)

    machine = _machine()
    assert f"torch {torch.__version__} ({torch.backends.cpu.get_cpu_capability()} kernels)" in machine
    assert machine.split(", ")[1] and "CPU cores" in machine


def test_lower_epochs_script_retrains_the_runs_weights_and_counts_each_epoch(tmp_path):
    import subprocess
    import sys

    import torch

    out, key = tmp_path / "exp", "prop1-f2fl+lower-ens2"
    run_experiment("write-b", TINY, out, seed=2, progress=False, only=["prop1-f2fl"], recipes=["lower-ens2"])
    script = Path(__file__).parents[2] / "scripts" / "lower_epochs.py"
    r = subprocess.run([sys.executable, str(script), str(out), key, str(tmp_path / "sweep"), "--every", "1",
                        "--epochs", "1", "--checkpoints", "1", "--heights", "45,60", "--trials", "1"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for lower in ("lower", "lower-seed3"):  # every member of the lower ensemble, at its own seed
        load = lambda run: torch.load(run / lower / "checkpoints" / "epoch-000001.pt", weights_only=False)["model"]  # noqa: E731
        retrained, original = load(tmp_path / "sweep" / "run"), load(out / "runs" / key)
        assert all(torch.equal(retrained[k], original[k]) for k in original)  # stopped early: the run's weights then
    for row in ("goal-floor+tangential-force", "goal-floor+horizontal-lag"):
        info = json.loads((tmp_path / "sweep" / f"eval-ulast-{row}" / "eval_info.json").read_text())
        passed = sum(e["success"] for e in info["per_episode"] if e["condition"]["paper_height_mm"] == 45.0)
        assert sorted({e["checkpoint"] for e in info["per_episode"]}) == [1]
        lag = "lag" in row
        assert (info["goal_floor_mm"], info["horizontal_lag_ms"], info["tangential_force_scale"]) == \
            (0.5, 40.0 if lag else 0.0, 1.0 if lag else 0.85)
        assert f"upper epoch last, {row}: trials passed of 1 per lower epoch" in r.stdout
    lag_part = r.stdout.split("horizontal-lag:")[1].split("tangential-force:")[0]  # the lag row's lines alone
    assert f"trained heights {passed} of 1, held out" in lag_part


def test_a_lower_layer_on_more_demonstrations_and_a_paper_sized_flat_model_are_big():
    from bilateral_il.evaluation.experiment import _big, _TrainJob

    prop1 = EXPERIMENTS["write-abc"].methods("core")[0]

    def job(recipe_name):
        settings = recipe_settings(prop1, EXPERIMENTS["write-abc"], PRESETS["paper"], recipe(recipe_name))
        return _TrainJob(f"prop1-f2fl+{recipe_name}", recipe_name, prop1, Path("run"), settings, Path("data"),
                         Path("data-x4"), None, Path("run"))

    paper = PRESETS["paper"]
    x4 = job("lower-x4+lower-ens2+upper-ens4")
    assert [p for p in x4.parts(0) if _big(x4, p, 0, paper)] == ["lower", "lower-seed1"]  # two: never at once
    assert not any(_big(j, p, 0, paper) for j in (job("lower-ens2"), job("upper-noise")) for p in j.parts(0))
    assert _big(x4, None, 0, paper)  # the whole job as one task (--tune, upper-select, dagger)
    mtrnn = next(m for m in EXPERIMENTS["write-abc"].methods("all") if m.key == "mtrnn-f2l")
    flat = _TrainJob("mtrnn-f2l", "paper", mtrnn, Path("run"), {}, Path("data"), Path("data"), None, Path("run"))
    assert _big(flat, None, 0, paper) and not _big(flat, None, 0, PRESETS["standard"])  # the paper's sizes, not half
    assert not _big(flat, "eval", 0, paper)


def test_a_free_process_trains_before_it_evaluates_and_runs_one_big_task_at_a_time():
    from bilateral_il.evaluation.experiment import _to_start, _TrainJob

    experiment, paper = EXPERIMENTS["write-abc"], PRESETS["paper"]
    prop1 = experiment.methods("core")[0]
    settings = recipe_settings(prop1, experiment, paper, recipe("lower-x4+lower-ens2+upper-ens4"))
    x4 = _TrainJob("prop1-f2fl+R", "lower-x4+lower-ens2+upper-ens4", prop1, Path("run-r"), settings, Path("data"),
                   Path("data-x4"), None, Path("run"))
    lstm = next(m for m in experiment.methods("all") if m.key == "lstm-f2fl")
    flat = _TrainJob("lstm-f2fl", "paper", lstm, Path("run-lstm"), {}, Path("data"), Path("data"), None,
                     Path("run-lstm"))
    floor = _TrainJob("prop1-f2fl+R+floor", "lower-x4+lower-ens2+upper-ens4", prop1, Path("run-r"), settings,
                      Path("data"), Path("data-x4"), None, Path("run"))
    after = {"prop1-f2fl+R": None, "lstm-f2fl": None, "prop1-f2fl+R+floor": "prop1-f2fl+R"}
    lower, lower1, upper = (x4, "lower"), (x4, "lower-seed1"), (x4, "upper")
    waiting = [(floor, None), lower1, upper, (flat, "eval")]
    # the evaluation waits behind a training task; the floor's row waits for its run
    assert _to_start(waiting, [lower], after, {}, 2, 0, paper) == [upper]
    # with no training task to start (the other big lower layer waits for the one running) the evaluation goes
    assert _to_start([lower1, (flat, "eval")], [lower], after, {}, 2, 0, paper) == [(flat, "eval")]
    trained = {"prop1-f2fl+R": {}}  # once its run is trained the floor's row starts, the evaluation beside it
    assert _to_start([(floor, None), (flat, "eval")], [], after, trained, 2, 0, paper) == [(floor, None), (flat, "eval")]
    assert _to_start(waiting, [lower, upper], after, {}, 2, 0, paper) == []  # no free process


def test_the_epochs_trained_count_the_share_of_an_epoch_a_budget_cut(tmp_path):
    from bilateral_il.evaluation.experiment import _epochs

    def run(name: str, **metrics) -> Path:
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.json").write_text(json.dumps({"epochs": 300} | metrics))
        return tmp_path / name

    cut = run("fsrnn", epochs_trained=1, last_epoch_share=0.25, epochs_share=0.25, budget_stopped=True)
    assert _epochs(cut) == {"model": {"trained": 0.25, "planned": 300, "budget_stopped": True}}
    resumed = run("mtrnn", epochs_trained=4, last_epoch_share=1.0, epochs_share=3.29, budget_stopped=True)
    assert _epochs(resumed)["model"]["trained"] == 3.29  # epoch 2 was cut, then a resume trained 3 and 4
    almost = run("cwrnn", epochs_trained=1, last_epoch_share=0.996, epochs_share=0.996, budget_stopped=True)
    assert _epochs(almost)["model"]["trained"] == 0.99  # rounded down: never a whole epoch
    older = run("lstm", epochs_trained=4, budget_stopped=True)  # written before the share was kept: whole epochs
    assert _epochs(older)["model"]["trained"] == 4 and isinstance(_epochs(older)["model"]["trained"], int)
    last_only = run("prop1", epochs_trained=108, last_epoch_share=0.38, budget_stopped=True)  # before epochs_share
    assert _epochs(last_only)["model"]["trained"] == 107.38


def test_write_abc_judges_the_papers_task_its_first_abc_and_evaluates_again_when_judged_otherwise(tmp_path):
    from bilateral_il.evaluation.experiment import _evaluated, _judged_sentence, _judged_texts
    assert EXPERIMENTS["write-abc"].judged_texts == 1
    assert all(EXPERIMENTS[n].judged_texts is None for n in ("write-b", "write-xyz", "wipe"))
    judged = {p: _judged_texts(EXPERIMENTS["write-abc"], PRESETS[p]) for p in PRESETS}
    assert judged == {"quick": (1, None), "standard": (3, 1), "paper": (3, 1)}  # quick's files hold one ABC
    assert _judged_texts(EXPERIMENTS["write-b"], PRESETS["paper"]) == (4, None)
    now = {"judge_version": JUDGE_VERSION, "trial_margin_texts": TRIAL_MARGIN_TEXTS}
    (tmp_path / "eval_info.json").write_text(json.dumps({"per_condition": {}, "judged_texts": None} | now))
    assert _evaluated(tmp_path, tmp_path, None) is not None and _evaluated(tmp_path, tmp_path, 1) is None  # all 3 ABC's
    (tmp_path / "eval_info.json").write_text(json.dumps({"per_condition": {}} | now))  # written before judged_texts
    assert _evaluated(tmp_path, tmp_path, None) is not None and _evaluated(tmp_path, tmp_path, 1) is None
    assert _evaluated(tmp_path, tmp_path / "none", None) is None
    # written before the margin: whole-file trials then ran for the demonstrations' mean length, so they run again;
    # trials judged on their first ABC had it
    (tmp_path / "eval_info.json").write_text(json.dumps({"per_condition": {}, "judge_version": JUDGE_VERSION}))
    assert _evaluated(tmp_path, tmp_path, None) is None
    (tmp_path / "eval_info.json").write_text(json.dumps({"per_condition": {}, "judged_texts": 1,
                                                         "judge_version": JUDGE_VERSION}))
    assert _evaluated(tmp_path, tmp_path, 1) is not None
    sentence = _judged_sentence({"judged_texts": {"text": "ABC", "deciding": 1, "written": 3}})
    assert "its first ABC passes (the paper's task): it runs for that share of a demonstration file of 3" in sentence
    assert "letters table" in sentence and "half a text more" in sentence
    wipe = _judged_sentence({"judged_texts": {"text": "wipe", "deciding": 1, "written": 2}})
    assert "its first wipe passes" in wipe and "half a wipe more" in wipe and "letters" not in wipe
    assert _judged_sentence({"judged_texts": None}) == _judged_sentence({}) == ""


def test_the_papers_verdict_asks_one_checkpoint_to_succeed_at_every_condition():
    from bilateral_il.evaluation.experiment import paper_verdict

    def by_checkpoint(**rates):
        return {c: {"success_rate": sum(r.values()) / len(r), "per_checkpoint": r} for c, r in rates.items()}

    assert paper_verdict(by_checkpoint(c70={"10": 1.0, "20": 0.0}, c45={"10": 1.0, "20": 1.0})) == "success"
    assert paper_verdict(by_checkpoint(c70={"10": 1.0, "20": 0.0}, c45={"10": 0.0, "20": 1.0})) == "partial success"
    assert paper_verdict(by_checkpoint(c70={"10": 0.0}, c45={"10": 0.0})) == "failure"
    one = {"70": {"success_rate": 0.3}, "45": {"success_rate": 0.1}}  # one checkpoint, several trials a condition
    assert paper_verdict(one) == "success"
    assert paper_verdict(one | {"20": {"success_rate": 0.0}}) == "partial success"
