"""Spec §10 acceptance tests on the real MuJoCo rig, with the thresholds of the foundation issue."""


from bilateral_il.control import preset
from bilateral_il.evaluation import sim_check


def test_t1_static_contact():
    r = sim_check.t1_static_contact(preset("sim"))
    assert max(r["force_sum_ratio"]) < 0.02
    assert max(r["max_angle_error_rad"]) < 1e-3
    assert r["normal_force_n"] > 0.4 and r["passed"]


def test_t2_t3_rfob_accuracy():
    t2, t3 = sim_check.t2_t3_rfob(preset("sim"))
    assert t2["loaded"] == [False, True, True] and max(t2["ratio_on_loaded_joints"]) < 0.05
    assert max(t3["ratio_on_loaded_joints"]) < 0.05
    assert 0.5 < t2["mean_normal_force_n"] < 0.9  # "a circle at about 0.7 N"


def test_t5_stability_over_gains():
    r = sim_check.t5_stability()
    assert {(x["kp"], x["cutoff_rad_s"]) for x in r["runs"]} >= {(900.0, 200.0), (121.0, 40.0)}
    assert r["passed"], [x for x in r["runs"] if not x["passed"]]


def test_t6_eraser_on_tilted_boards():
    r = sim_check.t6_eraser(preset("sim"))
    for tilt, v in r["tilts"].items():
        for d in v["directions"]:
            assert d["contact_ratio"] >= 0.95, (tilt, d)
            assert 0.5 <= d["mean_normal_force_n"] <= 3.0, (tilt, d)
            assert abs(d["mean_pass_length_mm"] / d["commanded_pass_length_mm"] - 1) <= 0.2, (tilt, d)


def test_operator_writes_legible_letters():
    """Foundation issue: B, ABC, XYZ at 20, 45, 70 mm within 3 mm Hausdorff after the best translation, one pen-down
    segment per stroke."""
    r = sim_check.writing_legibility(preset("sim"))
    assert len(r["runs"]) == 9
    for run in r["runs"]:
        assert all(h is not None and h <= 3.0 for h in run["hausdorff_mm"]), run
        assert all(a == b for a, b in (s.split("/") for s in run["segments"])), run
    assert r["passed"]
