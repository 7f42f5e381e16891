"""The ink judge: pen-down segments, bounces, shape after translation and size, per-letter verdicts."""

import numpy as np
import pytest

from bilateral_il.operator import OperatorStyle
from bilateral_il.operator.plan import writing_letters
from bilateral_il.tasks import (BOUNCE_MAX_S, SIZE_RANGE, best_fit, contact_runs, frechet, hausdorff, judge_letters,
                                resample)


def test_contact_runs_merge_bounces_and_invisible_gaps():
    fn = np.zeros(1000)
    fn[100:130] = 1.0  # 30 ms touch-down bounce ...
    fn[180:400] = 1.0  # ... then the stroke, 50 ms later
    fn[250] = 0.0  # a 1 ms stick-slip gap inside the stroke
    fn[420:425] = 1.0  # a lift-off tap 20 ms after the stroke
    fn[700:900] = 1.0  # a second stroke 300 ms later
    assert contact_runs(fn) == [(100, 425), (700, 900)]


def test_a_real_gap_splits_a_stroke():
    fn = np.zeros(1000)
    fn[100:400] = 1.0
    fn[250:270] = 0.0  # 20 ms off between two long pieces: a broken stroke
    assert len(contact_runs(fn)) == 2
    assert BOUNCE_MAX_S < 0.15


def test_distances_by_hand():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 1.0], [1.0, 1.0]])
    assert hausdorff(a, b) == pytest.approx(1.0)
    assert frechet(a, b) == pytest.approx(1.0)
    assert frechet(a, a[::-1]) == pytest.approx(1.0)  # Fréchet respects direction, Hausdorff does not
    assert hausdorff(a, a[::-1]) == 0.0
    square = resample(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], float), 0.01)
    fit = best_fit(square + [0.3, -0.2], square)
    np.testing.assert_allclose(fit.offset, [-0.3, 0.2], atol=2e-3)
    assert fit.size == pytest.approx(1.0, abs=2e-3) and fit.distance < 0.01
    # drawn 20 % large about (3, 1): laid back onto the template by 1 / 1.2 about its centroid (0.5, 0.5 moved)
    large = 1.2 * (square - 0.5) + 0.5 + [3.0, 1.0]
    fit = best_fit(large, square)
    assert fit.size == pytest.approx(1.2, abs=2e-3) and fit.distance < 0.01
    np.testing.assert_allclose(fit.offset, [-3.0, -1.0], atol=5e-3)
    np.testing.assert_allclose(fit.apply(large), square, atol=0.01)


def _ink_from_template(letters, offset=(0.0, 0.0), drop=None, size=1.0):
    """A perfect pen: each template stroke drawn at 1 kHz on the paper (w = 0), lifted 8 mm for 0.3 s between
    strokes; `drop` lifts it 1 mm for 30 ms in the middle of that stroke; `size` draws each letter that much larger
    about its centroid."""
    uvw, fn = [], []
    for _, strokes in letters:
        centre = np.concatenate(strokes).mean(0)
        for k, s in enumerate(strokes):
            s = centre + size * (s - centre)
            pts = np.column_stack([resample(s, 0.0001) + offset, np.zeros(len(resample(s, 0.0001)))])
            down = np.ones(len(pts))
            if drop is not None and drop == k:
                down[len(pts) // 3: len(pts) // 3 + 30] = 0.0
                pts[len(pts) // 3: len(pts) // 3 + 30, 2] = 0.001
            uvw.append(pts)
            fn.append(down)
            uvw.append(np.repeat(pts[-1:] + [0, 0, 0.008], 300, axis=0))
            fn.append(np.zeros(300))
    return np.concatenate(uvw), np.concatenate(fn)


def test_perfect_ink_passes_and_offset_is_reported():
    letters = writing_letters("B", 2, OperatorStyle())
    uv, fn = _ink_from_template(letters, offset=(0.004, -0.002))
    judged = judge_letters(uv, fn, letters)
    assert [j.success for j in judged] == [True, True]  # B written twice is judged twice
    assert judged[0].hausdorff_mm < 0.5
    np.testing.assert_allclose(judged[0].offset_mm, (4.0, -2.0), atol=0.3)
    assert judged[0].size == pytest.approx(1.0, abs=0.01)


def test_size_is_fitted_and_bounded():
    """A B written 15 % large is the same B (the demonstrations reach 1.22x); 1.5x or 0.6x is not."""
    letters = writing_letters("B", 1, OperatorStyle())
    uv, fn = _ink_from_template(letters, size=1.15)
    j = judge_letters(uv, fn, letters)[0]
    assert j.success and j.size == pytest.approx(1.15, abs=0.01) and j.hausdorff_mm < 0.5
    np.testing.assert_allclose(j.length_ratios, 1.0, atol=0.03)  # against the template's at its size, not 1.15
    for size in (1.5, 0.6):
        assert not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]
        j = judge_letters(*_ink_from_template(letters, size=size), letters)[0]
        assert not j.success and j.reasons == [f"drawn at {size:.2f}x the template's size, outside "
                                               f"{SIZE_RANGE[0]}-{SIZE_RANGE[1]}x"]


def test_broken_stroke_and_missing_bump_fail():
    letters = writing_letters("B", 1, OperatorStyle())
    uv, fn = _ink_from_template(letters, drop=1)
    j = judge_letters(uv, fn, letters)[0]
    assert not j.success and any("segments" in r or "length" in r for r in j.reasons)
    missing = [("B", letters[0][1][:2])]  # the lower bump never drawn
    uv, fn = _ink_from_template(missing)
    j = judge_letters(uv, fn, letters)[0]
    assert not j.success and j.segments == 2
    # three segments, but the third is the upper bump again: no size or place lays it onto the B
    upper_twice = [("B", [*letters[0][1][:2], letters[0][1][1]])]
    j = judge_letters(*_ink_from_template(upper_twice), letters)[0]
    assert not j.success and j.segments == 3 and j.hausdorff_mm > 5.0


def test_a_gap_without_motion_is_invisible_but_a_return_to_the_same_point_is_not():
    fn = np.zeros(600)
    fn[0:200] = 1.0
    fn[230:400] = 1.0  # 30 ms without contact
    still = np.zeros((600, 3))
    still[:, 0] = np.clip(np.arange(600), 0, 200) * 1e-4  # the pen stops at the end of the first run and stays
    assert len(contact_runs(fn, positions=still)) == 1
    away = still.copy()
    away[205:225, 2] = 0.008  # during the gap it lifts and comes back down where it lifted (B's two bumps)
    assert len(contact_runs(fn, positions=away)) == 2


def test_letters_out_of_place_fail():
    letters = writing_letters("AB", 1, OperatorStyle())
    uvw, fn = _ink_from_template(letters)
    from bilateral_il.tasks import judge_writing
    assert judge_writing(uvw, fn, letters)["success"]
    # the same strokes with the B written 10 mm lower than its place
    b_start = sum(len(resample(s, 0.0001)) + 300 for s in letters[0][1])
    moved = uvw.copy()
    moved[b_start:, 1] -= 0.010
    verdict = judge_writing(moved, fn, letters)
    assert not verdict["success"] and any("out of place" in r for r in verdict["reasons"])
    # the whole text written 15 % larger, places too, as the operator's style does: in place at its own spacing
    large = writing_letters("ABC", 1, OperatorStyle(letter_scale=1.15))
    verdict = judge_writing(*_ink_from_template(large), writing_letters("ABC", 1, OperatorStyle()))
    assert verdict["success"], verdict["reasons"]
    # every letter in its right shape but all piled on the first one's place
    piled = [(c, [st - np.concatenate(strokes).mean(0) + np.concatenate(large[0][1]).mean(0) for st in strokes])
             for c, strokes in large]
    verdict = judge_writing(*_ink_from_template(piled), writing_letters("ABC", 1, OperatorStyle()))
    assert not verdict["success"] and any("letters out of place: spaced at" in r for r in verdict["reasons"])


def test_a_short_stroke_may_be_drawn_over_itself_by_what_the_pens_skid_adds():
    """A's 12 mm bar in the demonstrations is up to 9.8 mm longer (landing and lifting skids); 20 mm more is not a
    skid."""
    from bilateral_il.tasks.writing import STROKE_EXTRA_MM
    letters = writing_letters("A", 1, OperatorStyle())
    legs, bar = letters[0][1]
    for back_mm, passes in ((4.0, True), (0.5 * (STROKE_EXTRA_MM - 1.0), True), (10.0, False)):
        direction = (bar[-1] - bar[0]) / np.linalg.norm(bar[-1] - bar[0])
        retraced = np.vstack([bar, bar[-1] - direction * back_mm / 1000, bar[-1]])  # back and forth along the bar
        j = judge_letters(*_ink_from_template([("A", [legs, retraced])]), letters)[0]
        assert j.success == passes and j.hausdorff_mm < 0.5, (back_mm, j.reasons)
        assert j.length_ratios[1] == pytest.approx(1 + 2 * back_mm / 12.0, abs=0.1)  # the 1 mm gate cuts the turn


def test_wiping_judge_coverage_and_contact():
    from bilateral_il.tasks import judge_wiping
    line = np.stack([np.linspace(-0.02, 0.02, 2000), np.zeros(2000)], axis=1)
    back_and_forth = np.concatenate([line, line[::-1], line, line[::-1]])
    fn = np.full(len(back_and_forth), 1.0)
    ok = judge_wiping(back_and_forth, fn, [line])
    assert ok["success"] and ok["coverage"][0] > 0.9 and ok["contact_ratio"] == 1.0
    fn[3000:3100] = 0.0  # a 100 ms loss of contact in the middle of the wipe
    fn[5000:5100] = 0.0
    bad = judge_wiping(back_and_forth, fn, [line])
    assert bad["contact_ratio"] < 1.0
    far = judge_wiping(back_and_forth + [0.0, 0.03], np.full(len(fn), 1.0), [line])
    assert not far["success"] and "erased" in far["reasons"][0]


def test_only_the_first_wipes_directions_decide_a_wipe_judged_on_its_first_wipe():
    from bilateral_il.tasks import judge_wiping
    from bilateral_il.tasks.wiping import contact_spans
    lines = [np.stack([np.linspace(-0.02, 0.02, 500) * np.cos(a), np.linspace(-0.02, 0.02, 500) * np.sin(a)], 1)
             for a in np.deg2rad([0.0, 90.0, 45.0])]
    strokes = lines * 2  # a file of two wipes of three directions
    lift = np.zeros((1000, 2))  # 1 s lifted between directions: a deliberate lift
    uv, fn = [], []
    for k, line in enumerate(strokes):
        wipe = np.concatenate([line, line[::-1]] * 2)
        force = np.full(len(wipe), 1.0)
        if k >= 3:
            force[500:800] = 0.0  # the second wipe: a 300 ms loss of contact in each direction
        uv += [wipe, lift + wipe[-1]]
        fn += [force, np.zeros(len(lift))]
    uv, fn = np.concatenate(uv), np.concatenate(fn)
    assert len(contact_spans(fn > 0.2)) == 6
    whole = judge_wiping(uv, fn, strokes)
    assert not whole["success"] and "contact" in whole["reasons"][-1] and whole["deciding_stop_tick"] is None
    first = judge_wiping(uv, fn, strokes, deciding_directions=3)
    assert first["success"] and len(first["coverage"]) == 3 and first["contact_ratio"] == 1.0
    assert first["deciding_stop_tick"] == 3 * 2000 + 2 * 1000
    fn[3000:5000] = 0.0  # the second direction never pressed: the third span is the second wipe's first direction
    late = judge_wiping(uv, fn, strokes, deciding_directions=3)
    assert not late["success"] and late["deciding_stop_tick"] == 3 * 3000 + 2000
    with pytest.raises(ValueError, match="deciding_directions 7"):
        judge_wiping(uv, fn, strokes, deciding_directions=7)


def test_only_the_deciding_letters_decide_success():
    from bilateral_il.tasks import judge_writing
    letters = writing_letters("AB", 2, OperatorStyle())  # A B A B: two texts of two letters
    written = letters[:3] + [("B", letters[3][1][:2])]  # the last B's lower bump never drawn
    uvw, fn = _ink_from_template(written)
    every = judge_writing(uvw, fn, letters)
    assert not every["success"] and (every["letters_ok"], every["letters_total"]) == (3, 4)
    first_text = judge_writing(uvw, fn, letters, deciding_letters=2)
    assert first_text["success"] and first_text["reasons"] == []
    assert (first_text["letters_ok"], first_text["letters_total"]) == (2, 2)
    assert [letter["success"] for letter in first_text["letters"]] == [True, True, True, False]  # all judged
    stops = [letter["stop_tick"] for letter in every["letters"]]
    assert stops == sorted(stops) and first_text["deciding_stop_tick"] == stops[1] < stops[3] < len(fn)
    assert not judge_writing(uvw, fn, letters, deciding_letters=4)["success"]
    with pytest.raises(ValueError, match="deciding_letters 5"):
        judge_writing(uvw, fn, letters, deciding_letters=5)


def test_what_is_written_after_the_judged_letters_does_not_decide():
    """A trial runs half a text past its judged texts: a policy that starts its next letter there still passes."""
    from bilateral_il.tasks import judge_writing
    letters = writing_letters("AB", 2, OperatorStyle())
    uvw, fn = _ink_from_template(letters)
    first_two = letters[:2]  # the file's letters, the trial writing on into the next text
    assert judge_writing(uvw, fn, first_two, deciding_letters=2)["success"]
    alone = judge_writing(uvw, fn, first_two)  # judged as all it writes, the next letters are extra
    assert not alone["success"] and "extra pen-down segments after the last letter" in alone["reasons"][-1]


def test_the_force_after_the_deciding_letters_does_not_decide():
    from bilateral_il.tasks import judge_writing
    letters = writing_letters("AB", 2, OperatorStyle())
    uvw, fn = _ink_from_template(letters)
    fn = np.asarray(fn, float).copy()
    first_text = judge_writing(uvw, fn, letters, deciding_letters=2)
    stop = first_text["deciding_stop_tick"]
    assert first_text["success"] and stop < len(fn)
    fn[stop + (len(fn) - stop) // 2] = 5.0  # a crash into the paper during the second text
    assert judge_writing(uvw, fn, letters, deciding_letters=2)["success"]
    whole = judge_writing(uvw, fn, letters)
    assert not whole["success"] and any(r.startswith("peak force 5.00 N") for r in whole["reasons"])
    fn[stop - 1] = 5.0  # within the first text's last stroke: it decides
    late = judge_writing(uvw, fn, letters, deciding_letters=2)
    assert not late["success"] and late["max_force_n"] == 5.0


def test_a_deciding_letter_short_of_a_stroke_fails_though_a_later_text_is_whole():
    from bilateral_il.tasks import judge_writing
    letters = writing_letters("AB", 2, OperatorStyle())
    written = [("A", letters[0][1]), ("B", letters[1][1][:2])] + letters[2:]  # the first B without its lower bump
    uvw, fn = _ink_from_template(written)
    verdict = judge_writing(uvw, fn, letters, deciding_letters=2)
    assert not verdict["success"] and verdict["reasons"][0].startswith("letter 2 (B)")
    assert [letter["deciding"] for letter in verdict["letters"]] == [True, True, False, False]
