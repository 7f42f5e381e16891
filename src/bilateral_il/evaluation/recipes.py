"""Recipes: departures from the paper's recipe (issue 6's ablations) in collection, training or run time, by name,
combined with `+`.

Kept apart from the experiment, without torch or MuJoCo, so that `bil experiment --help` lists them and stays quick.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace


class ExperimentError(ValueError):
    """A request (an experiment folder, a recipe) that cannot be run as asked; the message says why."""


@dataclass(frozen=True)
class Recipe:
    """A departure from the paper's recipe (issue 6's ablations), applied on top of every method it runs with;
    "paper" departs from nothing. Results of a recipe are keyed `<method>+<recipe>`."""

    dart_force_n: float = 0.0
    """Collect with DART-style pushes on the follower's tool (`bil collect --dart-force-n`)."""
    data_scale: int = 1
    """Demonstrations per condition, times the preset's."""
    rest_s: float | None = None
    """Collect with the hand holding still this long after the last lift (`bil collect --rest-s`; None: 0.5 s)."""
    first_descent_mm_s: float | None = None
    """Collect with the first descent at this speed (`bil collect --first-descent-mm-s`; None: 25 mm/s)."""
    lower_data_scale: int = 1
    """A hierarchy's lower layer trains on this many times the demonstrations of its upper layer."""
    passing_demos: bool = False
    """Collect only demonstrations that pass the judge against the operator's own strokes (`bil collect
    --passing-only`)."""
    train: dict = field(default_factory=dict)
    """`bil train` options over the method's (residual, ar, upper_epochs, …)."""
    interpolate: bool = True
    """Run time: interpolate the 50 Hz command over its 20 ms (False: hold it)."""
    upper_measure_every: int = 1
    """Run time: a hierarchy's upper layer reads the measured state at every N-th refresh (`bil eval
    --upper-measure-every`)."""
    horizontal_lag_ms: float = 0.0
    """Run time: the angles sent put the tip where the prediction of this many ms earlier put it horizontally (`bil
    eval --horizontal-lag-ms`)."""
    goal_floor_mm: float | None = None
    """Run time: while the pen touches, a Proposed I lower layer's goal lies at most this far under the tip (`bil
    eval --goal-floor-mm`); the other methods, whose goals are not follower states or who have none, run without."""
    tangential_force_scale: float = 1.0
    """Run time, writing: the tip force in the paper's plane that the predicted torque stands for, times this (`bil
    eval --tangential-force-scale`)."""
    dagger_rounds: int = 0
    """After training, `bil dagger` rounds on a hierarchy's upper layer (4 rollouts per trained condition and 100
    epochs each, clock labels)."""
    upper_candidates: int = 1
    """A hierarchy trains this many upper layers (seeds seed, seed + 1, …) and keeps the one whose closed-loop
    rollouts at the trained conditions pass most (evaluation/select.py)."""
    upper_epoch_scale: float = 1.0
    """A hierarchy's upper layer trains this share of the preset's upper epochs."""
    lower_epoch_scale: float = 1.0
    """A hierarchy's lower layer trains this share of the preset's epochs."""
    note: str = field(default="", compare=False)
    """What it changes, in a few words (`bil experiment --help`)."""

    @property
    def run_time_only(self) -> bool:
        """Changes nothing before evaluation, so it shares the run trained without it: with its run-time fields
        at their defaults it is the paper's recipe."""
        return replace(self, **{name: getattr(Recipe, name) for name in RUN_TIME_FIELDS}) == Recipe()

    def run_time(self, model: str) -> dict:
        """The run-time fields by the names `evaluate` takes them, for a method of `model`: the goal floor only for
        Proposed I, whose lower layer's goals are follower states (the other methods' are not, or they have none)."""
        fields = {name: getattr(self, name) for name in RUN_TIME_FIELDS}
        return fields | ({} if model == "prop1" else {"goal_floor_mm": None})

    @property
    def hand(self) -> dict:
        """The operator's settings over its defaults (`collect(..., hand=)`)."""
        from ..operator.collect import hand_overrides  # the operator imports MuJoCo; the CLI's help does not

        return hand_overrides(self.rest_s, self.first_descent_mm_s)


RUN_TIME_FIELDS = ("interpolate", "upper_measure_every", "horizontal_lag_ms", "goal_floor_mm", "tangential_force_scale")
"""The Recipe fields that act only when the trained model runs."""

RECIPES = {
    "paper": Recipe(),
    "residual": Recipe(train={"residual": True}, note="each target predicted as the follower's present value plus a "
                        "learned change"),
    # a letter is the same path of the tip at every paper height
    "upper-task": Recipe(train={"upper_task_space": True}, note="Proposed I on the 3-joint arm: the upper layer on the "
                         "tool tip's state, not the joints'"),
    "dart": Recipe(dart_force_n=0.3, note="collected with DART-style random pushes (0.3 N std, below "
                                          "2 Hz) on the follower's tool"),
    "more-data": Recipe(data_scale=4, note="4x the demonstrations"),
    "lower-x4": Recipe(lower_data_scale=4, note="a hierarchy's lower layer on 4x the demonstrations"),
    # as an operator repeats a take
    "passing-demos": Recipe(passing_demos=True, note="a demonstration that fails the judge against its own strokes "
                            "recorded again"),
    "hold": Recipe(interpolate=False, note="run time: the 50 Hz command held over its 20 ms, not interpolated"),
    # the follower draws larger than its command
    "horizontal-lag": Recipe(horizontal_lag_ms=40.0, note="run time: the tip's horizontal command 40 ms behind the "
                             "prediction"),
    "measure-every-5": Recipe(upper_measure_every=5, note="run time: the upper layer reads the measured state at "
                              "every 5th refresh"),
    # the force that moved both arms in teleoperation pushes the follower alone past its command
    "tangential-force": Recipe(tangential_force_scale=0.85, note="run time, writing: the predicted tip force in the "
                               "paper's plane at 0.85x, the press as predicted"),
    # as in the demonstrations: no slide as the pen lands
    "goal-floor": Recipe(goal_floor_mm=0.5, note="run time, Proposed I: the goal at most 0.5 mm under the "
                         "touching pen"),
    "upper-noise": Recipe(train={"upper_input_noise": 0.2}, note="noise 0.2 on the upper layer's inputs"),
    # after upper-noise in a combination: the angles' noise small, so that the paper's height stays readable
    "upper-angle-noise": Recipe(train={"upper_input_noise": 0.05, "upper_velocity_noise": 0.2,
                                       "upper_torque_noise": 0.2},
                                note="noise 0.05 on the angles, 0.2 on velocities and torques"),
    "upper-b8": Recipe(train={"upper_batch_size": 8}, note="the upper layer in batches of 8"),
    "time-warp": Recipe(train={"upper_time_warps": [0.8, 1.25]}, note="the upper layer also on its sequences at "
                        "0.8x and 1.25x the speed"),
    "goal-noise": Recipe(train={"goal_noise": 0.05}, note="the lower layer on goals plus noise 0.05"),
    "lower-noise": Recipe(train={"lower_input_noise": 0.2}, note="noise 0.2 on the lower layer's state "
                          "inputs, not its goals"),
    "goal-dip": Recipe(train={"lower_goal_dip_mm": 10.0}, note="the lower layer on goals moved up to 10 mm under "
                       "the paper"),
    # as an upper layer that cannot see the paper sets them
    "landing-dip": Recipe(train={"lower_goal_landing_dip_periods": 1}, note="the lower layer on the first "
                          "landing's goal up to a period's descent under the paper"),
    "landing-dip3": Recipe(train={"lower_goal_landing_dip_periods": 3}, note="over that period and the two after "
                           "it"),
    "lower-ar5": Recipe(train={"ar": 5}, note="a hierarchy's lower layer and every flat model at AR 5"),
    "upper-ar1": Recipe(train={"upper_ar": 1}, note="the upper layer at AR 1"),
    "dagger": Recipe(train={"upper_ar": 1}, dagger_rounds=3, note="3 DAgger rounds on the upper layer at AR 1"),
    "angle-weight": Recipe(train={"angle_weight": 10.0}, note="the joint angles' targets 10x in the loss"),
    "lower-aw": Recipe(train={"lower_angle_weight": 10.0}, note="the same for the lower layer alone"),
    # an update per 2 s of sequence, not per whole sequence
    "lower-tbptt": Recipe(train={"lower_chunk": 100}, note="the lower layer's BPTT truncated to 100 steps"),
    "upper-shift": Recipe(train={"upper_height_shifts_mm": [-12.0, 12.0]}, note="the upper layer also on its "
                          "sequences moved 12 mm up and down"),
    # as an episode at a held-out height starts
    "upper-shift-descent": Recipe(train={"upper_height_shift_descent": True}, note="with upper-shift: the shifted "
                                  "sequences start from the hover pose"),
    # so that no height lies 12 mm from the next one trained
    "upper-shift-fine": Recipe(train={"upper_height_shifts_mm": [-12.0, -6.0, 6.0, 12.0]}, note="instead of "
                               "upper-shift: shifts of -12, -6, 6, 12 mm"),
    "upper-shift-plane": Recipe(train={"upper_height_shift_plane_mm": 10.0}, note="with upper-shift: the shifted "
                                "sequences also moved up to 10 mm along the paper"),
    # so that it writes between the trained heights
    "lower-shift": Recipe(train={"lower_height_shifts_mm": [-6.0, 6.0]}, note="the lower layer also on its "
                          "sequences moved 6 mm up and down"),
    "long-rest": Recipe(rest_s=2.5, note="the hand still 2.5 s after the last lift, not 0.5"),
    # the upper layer's goal, 0.4 s ahead, then dips half as far into the paper
    "slow-landing": Recipe(first_descent_mm_s=12.5, note="the first descent at 12.5 mm/s, not 25"),
    "upper-e200": Recipe(train={"upper_epochs": 200}, note="200 upper epochs"),
    "upper-select": Recipe(upper_candidates=4, note="4 upper layers, the one whose closed-loop rollouts at the "
                           "trained conditions pass most kept"),
    "upper-e75": Recipe(upper_epoch_scale=0.75, note="75 % of the preset's upper epochs"),
    "upper-e50": Recipe(upper_epoch_scale=0.5, note="50 %"),
    "upper-e45": Recipe(upper_epoch_scale=0.45, note="45 %"),
    "upper-e25": Recipe(upper_epoch_scale=0.25, note="25 %"),  # with upper-ens8: eight in the time of four at 180
    # within the quick preset's 300 s here, so that no budget (the machine's speed) ends it
    "lower-e80": Recipe(lower_epoch_scale=0.8, note="80 % of the preset's epochs for a hierarchy's lower layer"),
    "upper-ens4": Recipe(train={"upper_ensemble": 4}, note="4 upper layers, their goals averaged"),
    # a seed's four can all err alike at a held-out landing
    "upper-ens8": Recipe(train={"upper_ensemble": 8}, note="8 of them"),
    "lower-ens2": Recipe(train={"lower_ensemble": 2}, note="2 lower layers, their commands averaged"),
    # a seed's two can both draw letters too large at a held-out height
    "lower-ens3": Recipe(train={"lower_ensemble": 3}, note="3 of them"),
}


FOUND_RECIPE = "upper-ar1+upper-b8+upper-noise+lower-x4+lower-aw+upper-shift+long-rest+lower-noise+upper-ens4+upper-e45" \
    "+upper-angle-noise+upper-shift-descent+upper-shift-fine+upper-shift-plane+lower-e80+lower-ens2"
"""Issue 6's best departure for writing so far (measured: the ablation in the README), run beside the paper's recipe
for the hierarchies of the writing experiments when --recipes is not given (Proposed I also with RUN_TIME_ROWS).
Its epochs fit the quick preset's 300 s per layer here, so that its numbers do not hang on the machine's
speed. The upper layers' small angle noise and height shifts 6 mm apart, from the hover pose and along the paper, are
what the standard preset's four B's a trial need (K's parts in docs/closed-loop.md).
Wiping runs the paper's recipe alone: it wiped 40 of 50 trials without a training budget (20 of 50 on a later
machine), the writing recipe's height shifts and rest are about the pen, and its 4x demonstrations of the long
wiping episodes do not fit the quick preset."""

RUN_TIME_ROWS = ("goal-floor+horizontal-lag", "goal-floor+tangential-force")
"""What Proposed I under the found recipe is evaluated again with by default (run time only: the same run): two
ways of drawing the follower's letters at the size commanded. The floor alone, a row until session 37, changed
little; the lag lifted the quick preset's runs but not the standard preset's."""


def spelled_out(name: str) -> str:
    """A recipe name with R, the found recipe's name in reports, written out (results are keyed by the full name)."""
    return "+".join(FOUND_RECIPE if part == "R" else part for part in name.split("+"))


def recipe(name: str) -> Recipe:
    """A recipe by name; `a+b` combines recipes a and b."""
    parts = name.split("+")
    bad = [p for p in parts if p not in RECIPES]
    if bad:
        raise ExperimentError(f"--recipes {bad[0]!r}: expected some of {', '.join(RECIPES)} (combined with +)")
    out = Recipe()
    for r in (RECIPES[p] for p in parts):
        out = Recipe(dart_force_n=max(out.dart_force_n, r.dart_force_n), data_scale=out.data_scale * r.data_scale,
                     rest_s=r.rest_s if r.rest_s is not None else out.rest_s,
                     first_descent_mm_s=r.first_descent_mm_s if r.first_descent_mm_s is not None
                     else out.first_descent_mm_s,
                     lower_data_scale=out.lower_data_scale * r.lower_data_scale,
                     passing_demos=out.passing_demos or r.passing_demos, train=out.train | r.train,
                     interpolate=out.interpolate and r.interpolate,
                     horizontal_lag_ms=max(out.horizontal_lag_ms, r.horizontal_lag_ms),
                     upper_measure_every=max(out.upper_measure_every, r.upper_measure_every),
                     goal_floor_mm=r.goal_floor_mm if r.goal_floor_mm is not None else out.goal_floor_mm,
                     tangential_force_scale=out.tangential_force_scale * r.tangential_force_scale,
                     dagger_rounds=max(out.dagger_rounds, r.dagger_rounds),
                     upper_candidates=max(out.upper_candidates, r.upper_candidates),
                     upper_epoch_scale=out.upper_epoch_scale * r.upper_epoch_scale,
                     lower_epoch_scale=out.lower_epoch_scale * r.lower_epoch_scale)
    for size in ("upper_ensemble", "lower_ensemble"):
        sizes = [p for p in parts if size in RECIPES[p].train]
        if len(set(sizes)) > 1:
            raise ExperimentError(f"--recipes {name!r}: {sizes[0]} and {sizes[1]} both set the number of "
                                  f"{size.split('_')[0]} layers; keep one")
    if (out.train.get("upper_ensemble") or 1) > 1 and (out.upper_candidates > 1 or out.dagger_rounds):
        raise ExperimentError(f"--recipes {name!r}: an upper-layer ensemble (upper-ens4, upper-ens8) does not "
                              "combine with upper-select or dagger, which choose or refine one upper layer")
    if out.train.get("upper_height_shift_plane_mm") and not out.train.get("upper_height_shifts_mm"):
        raise ExperimentError(f"--recipes {name!r}: upper-shift-plane moves upper-shift's sequences; add upper-shift")
    if out.train.get("upper_height_shift_descent") and not out.train.get("upper_height_shifts_mm"):
        raise ExperimentError(f"--recipes {name!r}: upper-shift-descent changes how upper-shift shifts; "
                              "add upper-shift")
    return out


def recipes_help() -> str:
    """Every recipe by name with its note, for `bil experiment --help`."""
    return ", ".join(name + (f" ({r.note})" if r.note else "") for name, r in RECIPES.items())
