"""The scripted operator: font, plan, constant-speed descent until contact is felt, press ramps, determinism."""

import numpy as np
import pytest

from bilateral_il.control import preset
from bilateral_il.operator import FONT, OperatorStyle, Task, check_reachable, check_text, demonstrate, layout
from bilateral_il.operator.font import LETTER_HEIGHT_MM, path_length
from bilateral_il.operator.hand import min_jerk
from bilateral_il.operator.plan import PHASES, split_at_corners, wiping_strokes


def test_font_has_every_capital_letter_30_mm_tall():
    assert sorted(FONT) == [chr(c) for c in range(ord("A"), ord("Z") + 1)]
    for letter, (width, strokes) in FONT.items():
        pts = np.concatenate(strokes)
        assert pts[:, 1].max() == pytest.approx(LETTER_HEIGHT_MM), letter
        assert all(len(s) >= 2 and path_length(s) > 5 for s in strokes), letter
        assert pts[:, 0].max() == pytest.approx(width, abs=1.0), letter


def test_text_checks_and_layout():
    assert check_text("abc") == "ABC"
    with pytest.raises(ValueError, match="'1'"):
        check_text("B1")
    letters = layout("ABC")
    pts = np.concatenate([s for letter in letters for s in letter])
    centre = (pts.min(0) + pts.max(0)) / 2
    assert np.all(np.abs(centre) < 0.005)  # centred on the paper


def test_min_jerk_profile():
    s = min_jerk(1000)
    assert s[-1] == pytest.approx(1.0) and s[0] > 0
    assert s[499] == pytest.approx(0.5, abs=2e-3)
    assert np.all(np.diff(s) >= 0)


def test_corners_split_strokes():
    pieces = split_at_corners(np.array([[0, 0], [1, 0], [1, 1]], float), 60)
    assert len(pieces) == 2
    assert len(split_at_corners(np.array([[0, 0], [1, 0], [2, 0.1]], float), 60)) == 1


def test_wiping_pattern_three_directions():
    strokes, pieces = wiping_strokes(2, OperatorStyle())
    assert len(strokes) == 6
    directions = [np.round(np.degrees(np.arctan2(*(p[0][1] - p[0][0])[::-1])) % 180) for p in pieces[:3]]
    assert directions == [0, 90, 45]


@pytest.mark.parametrize("height", [20.0, 70.0])
def test_descends_at_constant_speed_until_contact_is_felt(height):
    """The hand finds the paper by touch (spec §12 point 4): the felt height is the real one, within 1.5 mm."""
    arrays, op, _ = demonstrate(Task("write", "L", paper_height_mm=height), preset("sim"), max_seconds=4.5)
    assert op.surface_w == pytest.approx(height / 1000, abs=1.5e-3)
    descend = arrays["phase"] == PHASES["descend"]
    z = arrays["tip_pos_m"][descend, 2]
    speed = -np.diff(z)[200:-100] / 1e-3  # after the speed ramp, before the touch
    assert np.median(speed) == pytest.approx(0.025, rel=0.1)


def test_press_is_ramped_and_released_before_lifting():
    arrays, _, _ = demonstrate(Task("write", "L", paper_height_mm=45), preset("sim"))
    phase, fn = arrays["phase"], arrays["normal_force_n"]
    release = np.flatnonzero(phase == PHASES["release"])
    assert fn[release[0]] > 0.4 and fn[release[-1]] < 0.3  # the force comes down before the lift starts
    lift = phase == PHASES["lift"]
    assert fn[lift].mean() < 0.1


def test_demonstrations_are_deterministic_per_seed():
    def run(seed):
        rng = np.random.default_rng(seed)
        style = OperatorStyle.sample(rng, 0.6)
        arrays, _, _ = demonstrate(Task("write", "L", paper_height_mm=45), preset("sim"), style, rng, max_seconds=3.0)
        return arrays["follower"]
    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


def test_unreachable_tasks_are_refused_before_running():
    with pytest.raises(ValueError, match="does not fit on the paper"):
        check_reachable(Task("write", "ABCDEFGHIJKL", paper_height_mm=45))


def test_direct_teaching_moves_the_follower_alone():
    arrays, op, _ = demonstrate(Task("write", "L", paper_height_mm=45), preset("sim"), mode="direct")
    assert op.done and np.all(arrays["leader"] == 0.0)  # no leader: only the follower is kept
    assert arrays["normal_force_n"].max() > 0.3  # the hand pressed the pen on the paper through the follower


def test_dart_perturbation_moves_the_follower_and_the_operator_corrects():
    task = Task("write", "L", paper_height_mm=45)
    clean, _, _ = demonstrate(task, preset("sim"), rng=np.random.default_rng(0))
    pushed, op, _ = demonstrate(task, preset("sim"), rng=np.random.default_rng(0), dart_force_n=0.3)
    assert op.done
    gap = np.abs(pushed["follower"][:, 0::3] - pushed["leader"][:, 0::3]).max()
    assert gap > np.abs(clean["follower"][:, 0::3] - clean["leader"][:, 0::3]).max()  # off the nominal path
    from bilateral_il.operator.plan import writing_letters
    from bilateral_il.tasks import judge_writing
    verdict = judge_writing(task.frame.to_surface(pushed["tip_pos_m"]), pushed["normal_force_n"],
                            writing_letters("L", 1, OperatorStyle()))
    assert verdict["letters"][0]["segments"] == 1  # the operator still writes the letter


def test_a_longer_rest_holds_the_pen_still_after_the_last_lift():
    from bilateral_il.operator.collect import record_episode

    task = Task("write", "L", paper_height_mm=45)
    short, long = (record_episode(task, preset("sim"), np.random.default_rng(0), {}, hand=h) for h in (None, {"rest_s": 2.5}))
    assert short.meta["rest_s"] == 0.5 and long.meta["rest_s"] == 2.5
    assert long.duration_s - short.duration_s == pytest.approx(2.0, abs=0.002)
    tip = long.sim["tip_pos"][-2000:]  # the added rest: the pen held lifted (the hand's tremor aside)
    assert np.all(long.sim["normal_force"][-2000:] == 0) and tip[:, 2].min() > 0.045 + 0.005
    assert np.abs(tip - tip.mean(axis=0)).max() < 0.003


def test_a_slower_first_descent_lands_at_its_speed_and_leaves_the_other_descents_alone():
    from bilateral_il.operator.collect import record_episode
    from bilateral_il.operator.plan import PHASES

    task = Task("write", "L", 2, paper_height_mm=45)
    runs = [record_episode(task, preset("sim"), np.random.default_rng(0), {}, hand=h)
            for h in (None, {"first_descend_speed_m_s": 0.0125})]
    speeds = []
    for ep in runs:  # each descent's mean speed, from its first tick to contact
        edges = np.flatnonzero(np.diff((ep.sim["phase"] == PHASES["descend"]).astype(int))) + 1
        z = ep.sim["tip_pos"][:, 2]
        speeds.append([(z[a] - z[b]) / ((b - a) * 1e-3) for a, b in zip(edges[::2], edges[1::2])])
    (first, *rest), (slow_first, *slow_rest) = speeds
    assert first == pytest.approx(0.025, rel=0.15) and slow_first == pytest.approx(first / 2, rel=0.05)
    assert len(rest) == 1 and np.allclose(rest, slow_rest, rtol=0.05)
    assert runs[1].meta["first_descend_speed_m_s"] == 0.0125
    # the 45 mm it descends from the 90 mm hover, at half the speed: 1.8 s longer
    assert runs[1].duration_s - runs[0].duration_s == pytest.approx(1.8, abs=0.2)
