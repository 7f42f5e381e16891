"""Autonomous operation: the oracle through the policy interface, a frozen leader, the watchdog, bil eval and
its judging again."""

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
from bilateral_il.tasks import JUDGE_VERSION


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
    capsys.readouterr()
    assert main(["eval", str(run), "--heights", "45", "--horizontal-lag-ms", "150", "--out", str(tmp_path / "z")]) == 2
    assert "--horizontal-lag-ms 150 is out of range: valid is 0 to 100 ms" in capsys.readouterr().err
    assert main(["eval", str(run), "--heights", "45", "--tangential-force-scale", "3", "--out", str(tmp_path / "t")]) == 2
    assert "--tangential-force-scale 3 is out of range: valid is 0 to 2" in capsys.readouterr().err
    assert main(["eval", str(run), "--heights", "45", "--judged-texts", "2", "--out", str(tmp_path / "w")]) == 2
    assert "2 judged texts; expected 1 to the 1 its trials write" in capsys.readouterr().err
    assert main(["eval", str(run), "--heights", "45", "--trials", "1", "--judged-texts", "1", "--out",
                 str(tmp_path / "v"), "--quiet"]) == 0
    one = json.loads((tmp_path / "v" / "eval_info.json").read_text())
    assert one["judged_texts"] == 1 and one["per_episode"][0]["judge"]["letters_total"] == 1

    # judged again from the saved traces: an evaluation of judge version 1 (no version written) comes back as judged
    # now, with no trial run; a missing trace is named
    judged = json.loads((out / "eval_info.json").read_text())
    assert judged["judge_version"] == JUDGE_VERSION and judged["trials"] == 2
    older = {k: v for k, v in judged.items() if k not in ("judge_version", "trials", "task")}
    older["per_episode"] = [e | {"success": not e["success"], "judge": {}} for e in judged["per_episode"]]
    (out / "eval_info.json").write_text(json.dumps(older))
    traces = {p: p.stat().st_mtime_ns for p in (out / "episodes").iterdir()}
    capsys.readouterr()
    assert main(["eval", str(run), "--rejudge", "--out", str(out)]) == 0
    again = json.loads((out / "eval_info.json").read_text())
    assert json.loads(capsys.readouterr().out)["per_condition"]["35"]["trials"] == 4
    assert [e["success"] for e in again["per_episode"]] == [e["success"] for e in judged["per_episode"]]
    letters = lambda info: [e["judge"]["letters"] for e in info["per_episode"]]  # noqa: E731
    assert letters(again) == letters(judged)
    assert again["per_condition"] == judged["per_condition"] and again["judge_version"] == JUDGE_VERSION
    assert {p: p.stat().st_mtime_ns for p in (out / "episodes").iterdir()} == traces
    info = json.loads((out / "eval_info.json").read_text())
    (out / "eval_info.json").write_text(json.dumps(info | {"task": {"text": "B"}}))  # judged as another text
    assert main(["eval", str(run), "--rejudge", "--out", str(out)]) == 2
    assert "template strokes are not those of 'B' written 1 times" in capsys.readouterr().err
    (out / "eval_info.json").write_text(json.dumps(info))
    (out / "episodes" / "35-trial01-epoch2.parquet").unlink()
    assert main(["eval", str(run), "--rejudge", "--out", str(out)]) == 2
    assert "35-trial01-epoch2.parquet: a trial's trace is missing" in capsys.readouterr().err
    assert main(["eval", str(run), "--rejudge", "--out", str(tmp_path / "none")]) == 2
    assert "none: no eval_info.json to judge again" in capsys.readouterr().err


def test_horizontal_lag_sends_the_earlier_prediction_s_place_at_the_present_height():
    from bilateral_il.runtime.autonomous import AutonomousRig
    from bilateral_il.sim import SceneConfig, forward, inverse

    start = np.array([0.19, 0.009, 0.09])  # the writing tasks' hover pose
    q0 = inverse(start)
    # predictions that move the tip 1 mm along x and 0.5 mm down per model period
    tips = [start + np.array([1e-3, 0.0, -0.5e-3]) * (k + 1) for k in range(4)]
    targets = [np.zeros(9) for _ in tips]
    for target, tip in zip(targets, tips):
        target[0::3] = inverse(tip)
    for lag_ms, back in ((0.0, 0.0), (40.0, 2.0), (10.0, 0.5)):
        rig = AutonomousRig(SceneConfig(paper_height_mm=20.0), preset("sim"), q0, 200, horizontal_lag_ms=lag_ms)
        sent, before = [], rig.state[0::3].copy()  # before the first prediction: where the follower starts
        for target in targets:
            assert rig.advance(target) is None
            sent.append(forward(rig.rig.controller.command[0::3].copy()))  # interpolation ends on the sent command
        history = [before] * 2 + [t[0::3] for t in targets]
        for k, tip in enumerate(sent):
            i = k + 2 - back  # index of the prediction `back` periods before the k-th
            lo = int(np.floor(i))
            angles = history[lo] + (i - lo) * (history[min(lo + 1, len(history) - 1)] - history[lo])
            assert tip[:2] == pytest.approx(forward(angles)[:2], abs=1e-9), (lag_ms, k)
            assert tip[2] == pytest.approx(tips[k][2], abs=1e-9), (lag_ms, k)
    with pytest.raises(ValueError, match="horizontal_lag_ms must lie in"):
        AutonomousRig(SceneConfig(paper_height_mm=20.0), preset("sim"), q0, 10, horizontal_lag_ms=150.0)


def test_the_tangential_force_scale_scales_the_tip_force_in_the_papers_plane_and_keeps_the_press():
    from bilateral_il.runtime.autonomous import AutonomousRig
    from bilateral_il.sim import SceneConfig, inverse
    from bilateral_il.sim.kinematics import jacobian

    q0 = inverse(np.array([0.19, 0.009, 0.02]))  # the pen on the paper at 20 mm
    target = np.zeros(9)
    target[0::3] = q0
    force = np.array([0.3, -0.2, -0.6])  # a drag along the paper and the press [N]
    target[2::3] = jacobian(q0).T @ force
    rig = AutonomousRig(SceneConfig(paper_height_mm=20.0), preset("sim"), q0, 40, tangential_force_scale=0.7)
    assert rig.advance(target) is None
    sent = rig.rig.controller.command.copy()  # interpolation ends on the sent command
    assert np.linalg.solve(jacobian(q0).T, sent[2::3]) == pytest.approx([0.21, -0.14, -0.6], abs=1e-9)
    assert sent[0::3] == pytest.approx(q0) and target[2::3] == pytest.approx(jacobian(q0).T @ force)  # kept
    with pytest.raises(ValueError, match="for writing on the level paper"):
        AutonomousRig(SceneConfig(tilt_deg=10.0), preset("sim"), q0, 10, tangential_force_scale=0.7)
    with pytest.raises(ValueError, match="tangential_force_scale must lie in"):
        AutonomousRig(SceneConfig(paper_height_mm=20.0), preset("sim"), q0, 10, tangential_force_scale=-1.0)


def test_a_trial_runs_for_its_judged_texts_and_half_one_more(demo):
    """Whole-file trials too (judged_texts None): a policy as slow as the slower demonstrations finishes."""
    from bilateral_il.evaluation.evaluate import TRIAL_MARGIN_TEXTS, trial
    info = {"kind": "write", "text": "L", "repetitions": 2, "duration_s": 2.0}
    lengths = {}
    for judged in (None, 1):
        _, arrays, _, _, verdict = trial(FrozenPolicy(demo.leader[0]), info, {"paper_height_mm": 45.0},
                                         np.random.default_rng(0), preset("sim"), judged_texts=judged)
        lengths[judged] = len(arrays["tip_pos_m"])
        assert verdict["letters_total"] == (2 if judged is None else 1)
    assert lengths == {None: round(1000 * (2 + TRIAL_MARGIN_TEXTS)), 1: round(1000 * (1 + TRIAL_MARGIN_TEXTS))}


def test_a_wipe_judged_on_its_first_wipe_runs_three_quarters_and_judges_three_directions(demo):
    from bilateral_il.evaluation.evaluate import trial
    info = {"kind": "wipe", "text": None, "repetitions": 2, "duration_s": 2.0}
    lengths = {}
    for judged in (None, 1):
        _, arrays, _, _, verdict = trial(FrozenPolicy(demo.leader[0]), info, {"tilt_deg": 10.0},
                                         np.random.default_rng(0), preset("sim"), judged_texts=judged)
        lengths[judged] = len(arrays["tip_pos_m"])
        assert len(verdict["coverage"]) == (6 if judged is None else 3) and not verdict["success"]
    assert lengths == {None: 2500, 1: 1500}


def test_the_figure_of_a_judged_trial_keeps_the_deciding_letters_ink_and_templates():
    from bilateral_il.evaluation.evaluate import _deciding_part
    arrays = {"tip_pos_m": np.zeros((100, 3)), "normal_force_n": np.zeros(100)}
    strokes = [np.zeros((2, 2))] * 5
    verdict = {"deciding_stop_tick": 40, "letters": [{"expected_segments": 3, "deciding": True},
                                                     {"expected_segments": 2, "deciding": False}]}
    part, kept = _deciding_part(arrays, strokes, verdict)
    assert {k: len(v) for k, v in part.items()} == {"tip_pos_m": 40, "normal_force_n": 40} and len(kept) == 3
    assert len(_deciding_part(arrays, strokes, verdict | {"deciding_stop_tick": None})[0]["tip_pos_m"]) == 100
    wipe = {"deciding_stop_tick": 40, "coverage": [1.0, 1.0, 1.0]}  # a wipe's verdict: its deciding directions
    part, kept = _deciding_part(arrays, strokes, wipe)
    assert len(part["normal_force_n"]) == 40 and len(kept) == 3
