"""The training-cost benchmark: the stopping rule, its extrapolation, and a real (tiny) run."""

import json

import numpy as np

from bilateral_il.benchmarks.train_cost import extrapolate
from bilateral_il.cli import main


def test_extrapolation_is_log_linear_over_the_second_half():
    t = np.arange(1.0, 11.0)
    loss = np.exp(-0.5 * t)  # exactly log-linear: reaches e^-10 at t = 20
    assert np.isclose(extrapolate(t, loss, np.exp(-10.0)), 20.0)
    assert extrapolate(t, np.ones(10), 0.5) is None  # no downward trend: never


def test_train_cost_runs_on_a_tiny_budget(small_write_dataset, capsys):
    assert main(["bench", "--train-cost", str(small_write_dataset), "--budget-s", "0.5", "--methods",
                 "prop1-f2fl,cwrnn-f2fl"]) == 0
    out = json.loads(capsys.readouterr().out)
    prop = out["methods"]["prop1-f2fl"]["layers"]
    assert set(prop) == {"upper", "lower"} and prop["upper"]["ar"] == 5
    for layer in prop.values():
        assert layer["epochs"] >= 1
        for rule in layer["rules"].values():
            assert rule["reached"] == (layer["best_val_loss"] <= rule["target_val_loss"])
    assert "cwrnn-f2fl" in out["prop1_over_baseline"]["1"]
    assert main(["bench", "--train-cost", str(small_write_dataset), "--methods", "gru"]) == 2
