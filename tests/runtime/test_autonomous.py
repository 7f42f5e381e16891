"""Autonomous operation: the oracle through the policy interface, a frozen leader, the watchdog, bil eval."""

import json

import numpy as np
import pytest

from bilateral_il.cli import main
from bilateral_il.control import preset
from bilateral_il.evaluation.evaluate import judge
from bilateral_il.operator import Task
from bilateral_il.operator.collect import record_episode
from bilateral_il.runtime.autonomous import Perturbation, run_autonomous
from bilateral_il.runtime.policy import FrozenPolicy, OraclePolicy


@pytest.fixture(scope="module")
def demo():
    return record_episode(Task("write", "L", 2, paper_height_mm=45.0), preset("sim"), np.random.default_rng(3), {"seed": 3})


def _run(policy, demo, seed=0):
    rng = np.random.default_rng(seed)
    task = Task("write", "L", 2, paper_height_mm=45.0)
    arrays, reason = run_autonomous(policy, task.scene, preset("sim"), demo.view("follower", "pos")[0],
                                    demo.duration_s, Perturbation.sample(rng), rng)
    return judge(task, arrays, [np.array(s) for s in demo.meta["strokes_m"]]), reason


def test_oracle_succeeds_and_a_frozen_leader_fails(demo):
    verdicts = [_run(OraclePolicy(demo.leader), demo, seed)[0] for seed in range(3)]
    assert all(v["success"] for v in verdicts), [v["reasons"] for v in verdicts]
    frozen, _ = _run(FrozenPolicy(demo.leader[0]), demo)
    assert not frozen["success"] and "0 pen-down segments" in frozen["reasons"][0]


def test_watchdog_stops_a_command_outside_the_joint_range(demo):
    wild = demo.leader[0].copy()
    wild[3] = 3.0  # j2.pos far beyond its 1.3 rad limit
    verdict, reason = _run(FrozenPolicy(wild), demo)
    assert reason is not None and "j2.pos" in reason and "joint range" in reason


def test_eval_writes_lerobot_style_results(tmp_path, capsys):
    data, run, out = tmp_path / "d", tmp_path / "r", tmp_path / "e"
    assert main(["collect", "--text", "L", "--heights", "45", "--repetitions", "1", "--episodes-per-condition", "2",
                 "--out", str(data), "--quiet"]) == 0
    assert main(["train", "--data", str(data), "--model", "lstm", "--epochs", "2", "--checkpoint-every", "1",
                 "--hidden", "8", "--out", str(run), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--heights", "45,35", "--trials", "2", "--checkpoints", "1,2", "--out", str(out),
                 "--quiet"]) == 0
    info = json.loads((out / "eval_info.json").read_text())
    assert len(info["per_episode"]) == 8 and "pc_success" in info["aggregated"]
    assert set(info["per_condition"]) == {"45", "35"} and info["per_condition"]["35"]["trials"] == 4
    assert set(info["per_condition"]["45"]["per_checkpoint"]) == {"1", "2"}
    assert len(list((out / "episodes").glob("*.parquet"))) == 8 and (out / "ink-35.png").exists()
    e = info["per_episode"][0]
    assert {"condition", "seed", "success", "judge"} <= set(e) and "reasons" in e["judge"]
    trace = sorted((out / "episodes").glob("45-*.parquet"))[0]
    capsys.readouterr()
    assert main(["pe", "--trial", str(trace), "--data", str(data), "--n", "20", "--k", "5", "--stride", "20",
                 "--out", str(tmp_path / "pe.png")]) == 0
    assert (tmp_path / "pe.png").exists() and "j1.pos" in json.loads(capsys.readouterr().out)
    assert main(["eval", str(run), "--heights", "45", "--checkpoint", "7", "--out", str(tmp_path / "x")]) == 2
    assert "epoch-000007.pt: no such checkpoint" in capsys.readouterr().err
    assert main(["eval", str(tmp_path), "--heights", "45", "--out", str(tmp_path / "y")]) == 2
