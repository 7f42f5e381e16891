"""`bil tune`: Optuna with a real storage; two workers on one PostgreSQL study share the trials."""

import json
import os
import subprocess
import sys
import uuid

import optuna
import pytest

from bilateral_il.cli import main


@pytest.fixture
def small_dataset(small_write_dataset):
    return small_write_dataset


TUNE = ["--model", "lstm", "--scheme", "f2fl", "--epochs", "2", "--checkpoint-every", "1", "--quiet"]


def test_tune_sqlite_default(small_dataset, tmp_path, capsys):
    assert main(["tune", "--data", str(small_dataset), *TUNE, "--trials", "3", "--out", str(tmp_path / "t")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["complete_trials"] + out["pruned_trials"] == 3 and (tmp_path / "t/study.db").exists()
    study = optuna.load_study(study_name=out["study"], storage=f"sqlite:///{tmp_path / 't/study.db'}")
    assert all(t.state.is_finished() for t in study.trials)
    assert {"val_loss", "hold_baseline_val_loss"} <= set(study.best_trial.user_attrs)
    # each trial trains as `bil train` does by default: back-propagating through whole sequences
    trial_runs = sorted((tmp_path / "t/trials").glob("*/config.json"))
    assert trial_runs and all(json.loads(c.read_text())["train"]["chunk"] is None for c in trial_runs)


POSTGRES = os.environ.get("BIL_TEST_POSTGRES_URL")


@pytest.mark.skipif(POSTGRES is None, reason="needs a PostgreSQL server: .ci/run starts one (scripts/postgres.sh) "
                                              "and sets BIL_TEST_POSTGRES_URL")
def test_two_workers_share_one_postgres_study(small_dataset, tmp_path):
    name = f"ci-{uuid.uuid4().hex[:8]}"
    n = 6
    cmd = [sys.executable, "-m", "bilateral_il.cli", "tune", "--data", str(small_dataset), *TUNE, "--trials", str(n),
           "--storage", POSTGRES, "--study-name", name]
    workers = [subprocess.Popen([*cmd, "--out", str(tmp_path / f"w{i}"), "--seed", str(i)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True) for i in range(2)]
    outputs = [w.communicate(timeout=600) for w in workers]
    assert all(w.returncode == 0 for w in workers), [err[-3000:] for _, err in outputs]
    results = [json.loads(out) for out, _ in outputs]
    mine = [set(r["trials_this_worker"]) for r in results]
    assert mine[0] and mine[1] and not mine[0] & mine[1]  # both worked, no trial twice
    study = optuna.load_study(study_name=name, storage=POSTGRES)
    done = [t for t in study.trials if t.state.is_finished() and "skipped" not in t.user_attrs]  # complete or pruned
    assert len(done) == n and sorted(t.number for t in done) == sorted(mine[0] | mine[1])
    assert all(t.state.is_finished() for t in study.trials)  # none left running: none lost


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")  # the test's own ask() stands for the killed worker
def test_a_killed_workers_trial_is_failed_and_replaced(small_dataset, tmp_path, monkeypatch):
    """A RUNNING trial whose worker died (no heartbeat for the grace period) neither blocks nor counts."""
    import time

    from bilateral_il.data import load_dataset
    from bilateral_il.training import TrainConfig
    from bilateral_il.training import tune as tune_module

    monkeypatch.setattr(tune_module, "HEARTBEAT_S", 1)
    monkeypatch.setattr(tune_module, "GRACE_PERIOD_S", 1)
    url = f"sqlite:///{tmp_path / 'study.db'}"
    storage = tune_module._storage(url)
    study = optuna.create_study(study_name="s", storage=storage, direction="minimize")
    dead = study.ask()  # a trial a killed worker left RUNNING, its last heartbeat now old
    storage.record_heartbeat(dead._trial_id)
    time.sleep(2)
    cfg = TrainConfig(epochs=1, checkpoint_every=1)
    out = tune_module.tune(load_dataset(small_dataset), "lstm", "f2fl", None, cfg, 2, tmp_path, url, "s")
    study = optuna.load_study(study_name="s", storage=url)
    assert study.trials[0].state == optuna.trial.TrialState.FAIL
    assert out["complete_trials"] + out["pruned_trials"] == 2 and out["trials_this_worker"] == [1, 2]
