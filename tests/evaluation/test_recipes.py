"""Recipes by name: how they combine, what they refuse, and that the CLI's help can list them cheaply."""

import inspect
import subprocess
import sys

import pytest

from bilateral_il.evaluation.evaluate import evaluate
from bilateral_il.evaluation.recipes import (FOUND_RECIPE, RECIPES, ExperimentError, Recipe, recipe, recipes_help,
                                             spelled_out)


def test_recipes_combine():
    both = recipe("more-data+residual+hold")
    assert both.data_scale == 4 and both.train == {"residual": True} and not both.interpolate
    assert recipe("paper") == recipe("paper+paper")
    run_time = recipe("measure-every-5+hold")
    assert run_time.run_time_only and run_time.upper_measure_every == 5 and not run_time.interpolate
    assert not recipe("upper-noise+measure-every-5").run_time_only
    floor = recipe("lower-aw+goal-floor")
    assert floor.goal_floor_mm == 0.5 and recipe("goal-floor").run_time_only and recipe("paper").goal_floor_mm is None
    lag = recipe("goal-floor+horizontal-lag")
    assert lag.horizontal_lag_ms == 40.0 and lag.goal_floor_mm == 0.5 and lag.run_time_only
    assert recipe("paper").horizontal_lag_ms == 0.0
    # what evaluate takes, by its own names; the goal floor only under Proposed I, whose goals are follower states
    assert lag.run_time("prop1") == {"interpolate": True, "upper_measure_every": 1, "horizontal_lag_ms": 40.0,
                                     "goal_floor_mm": 0.5, "tangential_force_scale": 1.0}
    shaped = recipe("upper-ar1+tangential-force+goal-floor")  # its run is the one of upper-ar1
    assert not shaped.run_time_only and recipe("tangential-force+goal-floor").run_time_only
    assert shaped.run_time("prop1")["tangential_force_scale"] == 0.85
    assert lag.run_time("lstm")["goal_floor_mm"] is None and lag.run_time("prop2")["horizontal_lag_ms"] == 40.0
    assert set(lag.run_time("prop1")) <= set(inspect.signature(evaluate).parameters)
    lower = recipe("lower-x4+lower-aw")
    assert lower.lower_data_scale == 4 and lower.data_scale == 1 and lower.train == {"lower_angle_weight": 10.0}
    assert not lower.run_time_only and not recipe("dagger").run_time_only
    assert recipe("lower-aw+lower-tbptt").train == {"lower_angle_weight": 10.0, "lower_chunk": 100}
    rest = recipe("long-rest+lower-x4")
    assert rest.rest_s == 2.5 and rest.lower_data_scale == 4 and not rest.run_time_only and recipe("paper").rest_s is None
    landing = recipe("long-rest+slow-landing")
    assert landing.hand == {"rest_s": 2.5, "first_descend_speed_m_s": 0.0125} and recipe("paper").hand == {}
    assert not recipe("slow-landing").run_time_only
    select = recipe("upper-select+upper-e200+lower-x4")
    assert select.upper_candidates == 4 and select.train == {"upper_epochs": 200} and select.lower_data_scale == 4
    assert not select.run_time_only and recipe("paper").upper_candidates == 1
    ensemble = recipe("upper-ens4+upper-e75+lower-noise")
    assert ensemble.train == {"upper_ensemble": 4, "lower_input_noise": 0.2} and ensemble.upper_epoch_scale == 0.75
    assert not recipe("upper-e75").run_time_only and recipe("paper").upper_epoch_scale == 1.0
    assert recipe("upper-ens8+upper-e50").train == {"upper_ensemble": 8}
    assert recipe("upper-ens8+upper-e50").upper_epoch_scale == 0.5
    angles = recipe(FOUND_RECIPE + "+upper-angle-noise").train  # the later recipe's settings win
    assert [angles[f"upper_{k}_noise"] for k in ("input", "velocity", "torque")] == [0.05, 0.2, 0.2]
    descent = recipe("upper-shift+upper-shift-descent")
    assert descent.train == {"upper_height_shifts_mm": [-12.0, 12.0], "upper_height_shift_descent": True}
    with pytest.raises(ExperimentError, match="add upper-shift"):
        recipe("upper-shift-descent")
    assert recipe("upper-shift+upper-shift-plane").train["upper_height_shift_plane_mm"] == 10.0
    with pytest.raises(ExperimentError, match="add upper-shift"):
        recipe("upper-shift-plane")
    for clash in ("upper-ens4+upper-select", "dagger+upper-ens4", "upper-ens8+upper-select"):
        with pytest.raises(ExperimentError, match="does not combine"):
            recipe(clash)
    assert recipe("lower-ens3+upper-ens8").train == {"lower_ensemble": 3, "upper_ensemble": 8}
    for clash, layers in (("upper-ens4+upper-ens8", "upper"), ("lower-ens2+upper-ens4+lower-ens3", "lower")):
        with pytest.raises(ExperimentError, match=f"both set the number of {layers} layers"):
            recipe(clash)


def test_the_recipes_load_without_torch_or_mujoco_and_name_themselves_in_the_help():
    code = "import sys, bilateral_il.evaluation.recipes; print(sorted({'torch', 'mujoco'} & set(sys.modules)))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.strip() == "[]"
    text = recipes_help()
    assert all(name in text for name in RECIPES) and "upper-ens4 (4 upper layers, their goals averaged)" in text
    assert RECIPES["paper"] == Recipe(note="another") and RECIPES["hold"].run_time_only  # a note is no setting


def test_r_stands_for_the_found_recipe_as_the_reports_write_it():
    assert spelled_out("R+goal-floor") == FOUND_RECIPE + "+goal-floor"
    assert spelled_out("paper") == "paper" and spelled_out("upper-noise+R") == "upper-noise+" + FOUND_RECIPE
    assert spelled_out("R-less") == "R-less"  # only a whole part is R
    with pytest.raises(ExperimentError, match="'R-less'"):
        recipe(spelled_out("R-less"))
