"""`bil collect`, `bil replay` and `bil dataset` end to end, with their bad-input errors."""

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bilateral_il.cli import main
from bilateral_il.tasks import SIZE_RANGE

TUE = Path(__file__).resolve().parent / "fixtures" / "tue-1dof-bilateral"  # a copy of ../shared/data (MIT)


def bil(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "bilateral_il.cli", *args], capture_output=True, text=True, cwd=cwd)


def _digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "b"
    assert main(["collect", "--task", "write", "--text", "L", "--heights", "40,50", "--repetitions", "1",
                 "--episodes-per-condition", "1", "--seed", "0", "--out", str(out), "--quiet"]) == 0
    return out


def test_collect_is_bitwise_deterministic(dataset, tmp_path):
    again = tmp_path / "again"  # on two processes: each episode from its own seed, the same files
    assert main(["collect", "--task", "write", "--text", "L", "--heights", "40,50", "--repetitions", "1",
                 "--episodes-per-condition", "1", "--seed", "0", "--out", str(again), "--quiet", "--jobs", "2"]) == 0
    assert _digest(again) == _digest(dataset)
    info = json.loads((dataset / "meta/info.json").read_text())
    assert info["fps"] == 1000 and len(info["features"]["observation.state"]["names"]) == 9


def test_collect_appends_and_force_replaces(dataset, tmp_path):
    copy = tmp_path / "copy"
    args = ["collect", "--text", "L", "--heights", "45", "--repetitions", "1", "--seed", "5", "--quiet"]
    assert main([*args, "--out", str(copy)]) == 0
    assert main([*args, "--out", str(copy)]) == 0
    assert json.loads((copy / "meta/info.json").read_text())["total_episodes"] == 2
    assert main([*args, "--out", str(copy), "--force"]) == 0
    assert json.loads((copy / "meta/info.json").read_text())["total_episodes"] == 1


def test_wipe_collection(tmp_path):
    assert main(["collect", "--task", "wipe", "--tilts", "10", "--repetitions", "1", "--out", str(tmp_path / "w"),
                 "--quiet"]) == 0


def test_replay_json_and_png(dataset, tmp_path, capsys):
    assert main(["replay", str(dataset), "--episode", "0", "--mode", "bilateral", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["contact_ratio"] >= 0.95 and out["mean_normal_force_n"] > 0.3
    assert Path(out["png"]).read_bytes()[:4] == b"\x89PNG"
    assert main(["replay", str(dataset), "--episode", "0", "--mode", "position", "--paper-height-mm", "35",
                 "--json", "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out)["contact_ratio"] < 0.2


def test_dataset_info_plot_export(dataset, tmp_path, capsys):
    assert main(["dataset", "info", str(dataset)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 2 and info["conditions"] == {"paper_height_mm=40": 1, "paper_height_mm=50": 1}
    assert main(["dataset", "plot", str(dataset), "--episode", "1", "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["dataset", "export", str(dataset), "--format", "hdf5", "--out", str(tmp_path / "d.hdf5")]) == 0
    import h5py
    with h5py.File(tmp_path / "d.hdf5") as f:
        assert f["data/demo_0/actions"].shape[1] == 9 and "mask/train" in f and "env_args" in f["data"].attrs


def test_import_tue_mat(tmp_path, capsys):
    files = [str(p) for p in sorted(TUE.glob("*.mat"))]
    assert main(["dataset", "import", *files, "--out", str(tmp_path / "tue")]) == 0
    assert json.loads(capsys.readouterr().out) == {"dataset": str(tmp_path / "tue"), "total_episodes": 4, "fps": 2000.0}


@pytest.mark.parametrize("args, words", [
    (["collect", "--heights", "900", "--out", "d"], ["--heights", "900", "15 to 80 mm"]),
    (["collect", "--heights", "45", "--text", "B?", "--out", "d"], ["--text", "'?'"]),
    (["collect", "--task", "wipe", "--tilts", "-3", "--out", "d"], ["--tilts", "-3"]),
    (["collect", "--heights", "45", "--rest-s", "0", "--out", "d"], ["--rest-s 0.0", "above 0 up to 10 s"]),
    (["collect", "--heights", "45", "--dart-force-n", "3", "--out", "d"], ["--dart-force-n 3.0", "0 to 1 N"]),
    (["collect", "--heights", "45", "--first-descent-mm-s", "0.5", "--out", "d"],
     ["--first-descent-mm-s 0.5", "2 to 100 mm/s"]),
    (["replay", "nowhere"], ["nowhere", "not a dataset"]),
])
def test_bad_input(args, words, tmp_path):
    r = bil(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines
    assert not (tmp_path / "d").exists()


def test_bad_files(dataset, tmp_path):
    # a truncated parquet file
    broken = tmp_path / "broken"
    subprocess.run(["cp", "-r", str(dataset), str(broken)], check=True)
    f = broken / "data/chunk-000/file-000.parquet"
    f.write_bytes(f.read_bytes()[:300])
    r = bil("dataset", "info", str(broken))
    assert r.returncode == 2 and "file-000.parquet" in r.stderr and "truncated" in r.stderr
    # a CSV with a missing column
    (tmp_path / "log.csv").write_text("time_s,follower_j1_pos\n0,0\n0.001,0\n")
    r = bil("dataset", "import", str(tmp_path / "log.csv"), "--joints", "1", "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "log.csv: missing column 'follower_j1_vel'" in r.stderr
    assert not (tmp_path / "c").exists()
    # a dataset of another rate where 1000 Hz is required
    main(["dataset", "import", *map(str, sorted(TUE.glob("*.mat"))[:1]), "--out", str(tmp_path / "tue")])
    r = bil("replay", str(tmp_path / "tue"))
    assert r.returncode == 2 and "fps is 2000, this command needs 1000" in r.stderr
    # an episode that does not exist
    r = bil("replay", str(dataset), "--episode", "7")
    assert r.returncode == 2 and "--episode 7" in r.stderr


def test_passing_only_records_a_failed_demonstration_again(dataset, tmp_path, monkeypatch):
    import bilateral_il.operator.collect as collecting
    from bilateral_il.control import preset
    from bilateral_il.data import load_dataset
    from bilateral_il.evaluation.evaluate import demonstration_failure
    from bilateral_il.operator import Task

    tasks = [Task("write", "L", 1, paper_height_mm=h) for h in (40, 50)]
    plain = load_dataset(dataset)  # the same request without the check
    assert [demonstration_failure(e) for e in plain] == [None, None]  # a recorded L passes
    bent, meant = plain[0], plain[0].meta["strokes_m"]
    bent.meta["strokes_m"] = [(1.5 * np.array(s)).tolist() for s in meant]  # a larger L meant: drawn too small
    assert "template's size" in demonstration_failure(bent)
    bent.meta["strokes_m"] = [(np.array(s) * [-1.0, 1.0]).tolist() for s in meant]  # a mirrored L meant
    assert "Hausdorff" in demonstration_failure(bent)

    reject_first = lambda ep: "no" if ep.meta["seed"] == {"seed": 0, "episode": 0, "attempt": 0} else None  # noqa: E731
    _, stats = collecting.collect(tasks, 1, 0, preset("sim"), tmp_path / "gated", progress=False, accept=reject_first)
    assert stats["rejected_recordings"] == 1
    gated = load_dataset(tmp_path / "gated")
    assert [e.meta["seed"]["attempt"] for e in gated] == [1, 0]
    assert gated[0].meta["style"] != plain[0].meta["style"]  # the next style of episode 0's generator
    assert gated[1].meta["style"] == plain[1].meta["style"]  # episode 1 as without the check

    monkeypatch.setattr(collecting, "MAX_ATTEMPTS", 2)
    with pytest.raises(collecting.CollectError, match=r"write L at \{'paper_height_mm': 40\}: no demonstration passed "
                                                      r"in 2 recordings \(episode 0; the last: always\)"):
        collecting.collect(tasks, 1, 0, preset("sim"), tmp_path / "never", progress=False,
                           accept=lambda ep: "always")
    assert not (tmp_path / "never").exists()
    assert main(["collect", "--text", "L", "--heights", "45", "--repetitions", "1", "--passing-only", "--quiet",
                 "--out", str(tmp_path / "cli")]) == 0
    recorded = load_dataset(tmp_path / "cli")[0].meta
    assert recorded["seed"] == {"seed": 0, "episode": 0, "attempt": 0}
    import mujoco  # a MuJoCo release can move the contacts: each demonstration names the one it was recorded with
    assert recorded["physics"] == f"MuJoCo {mujoco.__version__}"


def test_dataset_judge_counts_passing_demonstrations(dataset, tmp_path, capsys):
    assert main(["dataset", "judge", str(dataset)]) == 0
    verdicts = json.loads(capsys.readouterr().out)
    assert {k: (v["demonstrations"], v["passing"], v["failing"]) for k, v in verdicts.items()} == \
        {"40": (1, 1, []), "50": (1, 1, [])}
    assert all(0 < v["median_hausdorff_mm"] <= v["max_hausdorff_mm"] < 3.5 for v in verdicts.values())
    assert all(SIZE_RANGE[0] < v["size_range"][0] <= v["size_range"][1] < SIZE_RANGE[1] for v in verdicts.values())
    assert main(["dataset", "judge", str(dataset), "--nominal"]) == 0  # the template a policy's trials meet
    assert set(json.loads(capsys.readouterr().out)) == {"40", "50"}
    assert main(["dataset", "judge", str(dataset), "--leader"]) == 0  # the leader's path: no tracking error in it
    leader = json.loads(capsys.readouterr().out)
    assert all(leader[k]["passing"] == 1 and leader[k]["median_hausdorff_mm"] < verdicts[k]["median_hausdorff_mm"]
               for k in verdicts), (leader, verdicts)
    files = sorted(str(p) for p in TUE.glob("*.mat"))[:1]
    assert main(["dataset", "import", *files, "--out", str(tmp_path / "tue")]) == 0  # a real rig's: no ground truth
    r = bil("dataset", "judge", str(tmp_path / "tue"))
    assert r.returncode == 2 and "only simulated writing or wiping demonstrations can be judged" in r.stderr, r.stderr
