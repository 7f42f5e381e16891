"""Spec §10 T4: oracle replay of B demonstrations recorded at 45 mm, with the paper moved by ±5 mm."""

import numpy as np
import pytest

from bilateral_il.control import preset
from bilateral_il.operator import Task
from bilateral_il.operator.collect import record_episode
from bilateral_il.runtime import replay as replay_module
from bilateral_il.runtime.replay import contact_figures, replay, shift_sweep
from bilateral_il.sim import SceneConfig
from bilateral_il.tasks import INK_FORCE_N


@pytest.fixture(scope="module")
def demos():
    gains = preset("sim")
    return [record_episode(Task("write", "B", 1, paper_height_mm=45.0), gains, np.random.default_rng(s), {"seed": s})
            for s in (11, 12)]


def test_ink_threshold_matches_the_judge():
    assert replay_module.INK_FORCE_N == INK_FORCE_N


def test_replay_at_the_recorded_height(demos):
    f = contact_figures(replay(demos[0], SceneConfig(paper_height_mm=45.0), preset("sim")), demos[0])
    assert f["contact_ratio"] >= 0.95


def test_bilateral_adapts_and_position_does_not(demos):
    rows = {(r["mode"], r["shift"]): r for r in shift_sweep(demos, [-5.0, 5.0], preset("sim"))}
    for shift in (-5.0, 5.0):
        b = rows[("bilateral", shift)]
        assert b["contact_ratio_min"] >= 0.9
        assert abs(b["mean_normal_force_n"] / b["demo_mean_normal_force_n"] - 1) <= 0.5
    assert rows[("position", 5.0)]["mean_normal_force_n"] >= 2 * rows[("position", 5.0)]["demo_mean_normal_force_n"]
    assert rows[("position", -5.0)]["contact_ratio_mean"] < 0.2
