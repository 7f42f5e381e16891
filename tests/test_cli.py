"""`bil` end to end: help, version, the rig demo's files, the checks' JSON, the benchmark, and bad input."""

import json
import subprocess
import sys

import pytest

from bilateral_il import __version__
from bilateral_il.cli import main


def bil(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "bilateral_il.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_help_and_version():
    r = bil("--help")
    assert r.returncode == 0 and "demo" in r.stdout and "sim" in r.stdout and "bench" in r.stdout
    assert bil("--version").stdout.strip() == f"bil {__version__}"
    assert "--paper-height-mm" in bil("demo", "--help").stdout


def test_experiment_help_lists_every_recipe_and_the_default():
    from bilateral_il.evaluation.recipes import FOUND_RECIPE, RECIPES

    text = " ".join(bil("experiment", "--help").stdout.split()).replace("- ", "-")  # argparse wraps lines, also at hyphens
    assert FOUND_RECIPE in text, "the --recipes help names another default"
    missing = [name for name in RECIPES if name not in text]
    assert not missing, f"--recipes help lacks {missing}"


def test_experiment_reads_r_as_the_found_recipe(tmp_path):
    # refused before any work: wiping takes no tangential force scale; an unexpanded R would be an unknown recipe
    r = bil("experiment", "wipe", "--recipes", "R+tangential-force", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "+tangential-force': tangential-force is for writing" in r.stderr
    assert not (tmp_path / "x").exists()


def test_demo_writes_png_and_json(tmp_path, capsys):
    assert main(["demo", "--text", "L", "--paper-height-mm", "45", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "ink.png").read_bytes()[:4] == b"\x89PNG"
    figures = json.loads((tmp_path / "tracking.json").read_text())
    assert figures["letters"][0]["success"] and figures["condition"] == {"paper_height_mm": 45.0}
    assert json.loads(capsys.readouterr().out)["letters"][0]["segments"] == 1
    # nothing is overwritten without --force
    assert main(["demo", "--text", "L", "--paper-height-mm", "45", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err


def test_wipe_demo(tmp_path):
    assert main(["demo", "--task", "wipe", "--tilt-deg", "5", "--duration-s", "4", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "tracking.json").read_text())["condition"] == {"tilt_deg": 5.0}


@pytest.mark.parametrize("args, words", [
    (["demo", "--paper-height-mm", "900"], ["--paper-height-mm", "900", "15 to 80 mm"]),
    (["demo", "--task", "wipe", "--tilt-deg", "40"], ["--tilt-deg", "40", "0 to 25 deg"]),
    (["demo", "--paper-height-mm", "45", "--text", "B7"], ["--text", "'7'", "A-Z"]),
    (["demo", "--paper-height-mm", "45", "--duration-s", "-3"], ["--duration-s", "-3", "positive"]),
    (["demo", "--paper-height-mm", "45", "--text", "ABCDEFGHIJKL"], ["--text", "does not fit"]),
])
def test_bad_input_is_one_line_and_exit_code_2(args, words, tmp_path):
    r = bil(*args, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_sim_check_prints_json_with_a_flag_per_test():
    r = bil("sim", "check")
    out = json.loads(r.stdout)
    assert set(out) == {"T1", "T2", "T3", "T5", "T6", "writing", "passed"}
    assert all("passed" in out[k] for k in ("T1", "T2", "T3", "T5", "T6"))
    assert r.returncode == (0 if out["passed"] else 1) and out["passed"]
