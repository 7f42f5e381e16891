"""`bil`: the command line. Thin: parse, validate, call the packages, print.

Errors a user can fix (a value out of range, an unknown letter, an existing output) end with exit code 2 and one
line on stderr that names the option, its value and what was expected.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .memory import keep_freed_memory


class UsageError(ValueError):
    """A bad option value: reported as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (`bil demo: error: …`), not the whole usage text."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(name: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} {text!r} is not a number") from None
        if not np.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"got {text}, expected a positive number of seconds")
        return value
    return parse


def _fresh_output(out: Path, force: bool, names: tuple[str, ...]) -> None:
    existing = [n for n in names if (out / n).exists()]
    if existing and not force:
        raise UsageError(f"--out {out} already holds {', '.join(existing)}: choose another folder or pass --force")


def _task_from_args(args):
    from .operator import Task, check_text
    from .sim import PAPER_HEIGHT_RANGE_MM, TILT_RANGE_DEG, check_range

    if args.task == "write":
        if args.paper_height_mm is None:
            raise UsageError("--task write needs --paper-height-mm (valid: "
                             f"{PAPER_HEIGHT_RANGE_MM[0]:g} to {PAPER_HEIGHT_RANGE_MM[1]:g} mm)")
        _checked("--paper-height-mm", check_range, "--paper-height-mm", args.paper_height_mm, PAPER_HEIGHT_RANGE_MM, "mm")
        text = _checked("--text", check_text, args.text)
        return Task("write", text, args.repetitions, paper_height_mm=args.paper_height_mm)
    if args.tilt_deg is None:
        raise UsageError(f"--task wipe needs --tilt-deg (valid: {TILT_RANGE_DEG[0]:g} to {TILT_RANGE_DEG[1]:g} deg)")
    _checked("--tilt-deg", check_range, "--tilt-deg", args.tilt_deg, TILT_RANGE_DEG, "deg")
    return Task("wipe", repetitions=args.repetitions, tilt_deg=args.tilt_deg)


def _checked(option: str, fn, *args):
    try:
        return fn(*args)
    except ValueError as e:
        message = str(e)
        raise UsageError(message if message.startswith(option) else f"{option}: {message}") from None


def cmd_demo(args) -> int:
    from .control import preset
    from .evaluation.rig_demo import run_rig_demo
    from .operator import OperatorStyle, check_reachable

    task = _task_from_args(args)
    rng = np.random.default_rng(args.seed)
    style = OperatorStyle.sample(rng, 0.6 if task.kind == "write" else 1.0) if args.style == "random" else OperatorStyle()
    _checked("--text" if task.kind == "write" else "--tilt-deg", check_reachable, task, style)
    out = Path(args.out)
    _fresh_output(out, args.force, ("ink.png", "tracking.json"))
    gains = preset(args.gains)
    figures = run_rig_demo(task, gains, out, style, rng, args.duration_s)
    summary = {k: figures[k] for k in ("duration_s", "realtime_factor", "contact_ratio_in_strokes",
                                       "mean_normal_force_in_strokes_n")}
    if task.kind == "write":
        summary["letters"] = [{k: j[k] for k in ("letter", "segments", "expected_segments", "hausdorff_mm", "success")}
                              for j in figures["letters"]]
    else:
        summary["directions"] = figures["directions"]
    print(json.dumps(summary, indent=2))
    print(f"wrote {out / 'ink.png'} and {out / 'tracking.json'}", file=sys.stderr)
    return 0


def _floats(name: str):
    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
        if not values:
            raise argparse.ArgumentTypeError("expected at least one value")
        return values
    return parse


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"got {value}, expected an integer >= 1")
    return value


def _dataset_error(fn, *args, **kwargs):
    """Run fn; a DatasetError or a ValueError about a file becomes a one-line usage error."""
    from .data import DatasetError

    try:
        return fn(*args, **kwargs)
    except (DatasetError, ValueError, FileNotFoundError) as e:
        raise UsageError(str(e)) from None


def cmd_collect(args) -> int:
    from .control import preset
    from .operator import Task
    from .operator.collect import collect, default_repetitions, hand_overrides
    from .sim import PAPER_HEIGHT_RANGE_MM, TILT_RANGE_DEG, check_range

    reps = args.repetitions or default_repetitions(args.task, args.text)
    if not (np.isfinite(args.dart_force_n) and 0 <= args.dart_force_n <= 1.0):
        raise UsageError(f"--dart-force-n {args.dart_force_n} N is out of range: valid is 0 to 1 N")
    if args.rest_s is not None and not (np.isfinite(args.rest_s) and 0 < args.rest_s <= 10.0):
        raise UsageError(f"--rest-s {args.rest_s} s is out of range: valid is above 0 up to 10 s")
    first = args.first_descent_mm_s
    if first is not None and not (np.isfinite(first) and 2.0 <= first <= 100.0):
        raise UsageError(f"--first-descent-mm-s {first} mm/s is out of range: valid is 2 to 100 mm/s")
    if args.task == "write":
        if not args.heights:
            raise UsageError("--task write needs --heights MM,MM,... (valid: "
                             f"{PAPER_HEIGHT_RANGE_MM[0]:g} to {PAPER_HEIGHT_RANGE_MM[1]:g} mm)")
        for h in args.heights:
            _checked("--heights", check_range, "--heights", h, PAPER_HEIGHT_RANGE_MM, "mm")
        text = _checked("--text", check_text_arg, args.text)
        tasks = [Task("write", text, reps, paper_height_mm=h) for h in args.heights]
    else:
        if not args.tilts:
            raise UsageError(f"--task wipe needs --tilts DEG,DEG,... (valid: {TILT_RANGE_DEG[0]:g} to {TILT_RANGE_DEG[1]:g} deg)")
        for a in args.tilts:
            _checked("--tilts", check_range, "--tilts", a, TILT_RANGE_DEG, "deg")
        tasks = [Task("wipe", repetitions=reps, tilt_deg=a) for a in args.tilts]
    out = Path(args.out)
    accept = None
    if args.passing_only:
        from .evaluation.evaluate import demonstration_failure as accept
    info, stats = _dataset_error(collect, tasks, args.episodes_per_condition, args.seed, preset(args.gains), out,
                                 args.force, args.sensor_noise_rad, not args.quiet, args.direct_teaching,
                                 args.dart_force_n, hand_overrides(args.rest_s, first), accept, args.jobs)
    print(json.dumps({"dataset": str(out), "total_episodes": info.total_episodes, **stats}, indent=2))
    return 0


def check_text_arg(text: str) -> str:
    from .operator import check_text

    return check_text(text)


def cmd_replay(args) -> int:
    from .control import preset
    from .data import load_dataset
    from .evaluation.plots import ink_figure
    from .operator import Task
    from .runtime.replay import contact_figures, replay
    from .sim import PAPER_HEIGHT_RANGE_MM, TILT_RANGE_DEG, SceneConfig, check_range

    episodes = _dataset_error(load_dataset, args.dataset, require_fps=1000)
    if args.sweep is not None:
        from .runtime.replay import shift_sweep

        rows = _dataset_error(shift_sweep, episodes, args.sweep, preset(args.gains))
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            print("| mode | shift | contact ratio (mean, min) | mean f_n [N] | demonstration f_n [N] |\n| --- | --- | --- | --- | --- |")
            for r in rows:
                print(f"| {r['mode']} | {r['shift']:+g} | {r['contact_ratio_mean']:.3f}, {r['contact_ratio_min']:.3f} | "
                      f"{r['mean_normal_force_n']:.2f} | {r['demo_mean_normal_force_n']:.2f} |")
        return 0
    if not 0 <= args.episode < len(episodes):
        raise UsageError(f"--episode {args.episode} does not exist: the dataset has episodes 0 to {len(episodes) - 1}")
    ep = episodes[args.episode]
    kind = ep.meta.get("task_kind")
    if kind not in ("write", "wipe"):
        raise UsageError(f"episode {args.episode} is not a simulated writing or wiping demonstration")
    condition = dict(ep.meta["condition"])
    if args.paper_height_mm is not None:
        if kind != "write":
            raise UsageError("--paper-height-mm applies to writing episodes; this one wipes (use --tilt-deg)")
        _checked("--paper-height-mm", check_range, "--paper-height-mm", args.paper_height_mm, PAPER_HEIGHT_RANGE_MM, "mm")
        condition = {"paper_height_mm": args.paper_height_mm}
    if args.tilt_deg is not None:
        if kind != "wipe":
            raise UsageError("--tilt-deg applies to wiping episodes; this one writes (use --paper-height-mm)")
        _checked("--tilt-deg", check_range, "--tilt-deg", args.tilt_deg, TILT_RANGE_DEG, "deg")
        condition = {"tilt_deg": args.tilt_deg}
    arrays = _dataset_error(replay, ep, SceneConfig(**condition), preset(args.gains), args.mode)
    figures = {"episode": args.episode, "mode": args.mode, "recorded_condition": ep.meta["condition"],
               "condition": condition, **contact_figures(arrays, ep)}
    task = Task(kind, ep.meta.get("text") or "B", **condition)
    out = Path(args.out)
    png = out / f"replay-ep{args.episode}-{args.mode}-{'-'.join(f'{v:g}' for v in condition.values())}.png"
    strokes = [np.array(s) for s in ep.meta.get("strokes_m", [])]
    ink_figure(png, task.frame.to_surface(arrays["tip_pos_m"])[:, :2], arrays["normal_force_n"], strokes,
               f"{args.mode} replay of episode {args.episode} at {condition}")
    figures["png"] = str(png)
    print(json.dumps(figures, indent=2) if args.json else
          f"contact_ratio {figures['contact_ratio']:.3f}, mean normal force {figures['mean_normal_force_n']:.2f} N "
          f"(demonstration {figures['demo_mean_normal_force_n']:.2f} N); wrote {png}")
    return 0


def cmd_dataset(args) -> int:
    from .data import load_dataset, write_episodes
    from .data.summary import dataset_summary

    if args.dataset_command == "info":
        episodes = _dataset_error(load_dataset, args.dataset)
        print(json.dumps(dataset_summary(episodes), indent=2))
    elif args.dataset_command == "plot":
        from .evaluation.plots import episode_figure
        from .operator import Task

        episodes = _dataset_error(load_dataset, args.dataset)
        if not 0 <= args.episode < len(episodes):
            raise UsageError(f"--episode {args.episode} does not exist: the dataset has episodes 0 to {len(episodes) - 1}")
        ep = episodes[args.episode]
        ink = strokes = None
        if ep.meta.get("task_kind") in ("write", "wipe") and "tip_pos" in ep.sim:
            task = Task(ep.meta["task_kind"], ep.meta.get("text") or "B", **ep.meta["condition"])
            ink = task.frame.to_surface(ep.sim["tip_pos"])[:, :2]
            strokes = [np.array(s) for s in ep.meta.get("strokes_m", [])]
        out = Path(args.out or f"{args.dataset}/plots/episode-{args.episode}.png")
        episode_figure(out, ep, ink, strokes, f"{args.dataset}: episode {args.episode} ({ep.task}, {ep.fps:g} Hz)")
        print(f"wrote {out}")
    elif args.dataset_command == "judge":
        from .evaluation.evaluate import judge_demonstrations

        episodes = _dataset_error(load_dataset, args.dataset)
        try:
            verdicts = judge_demonstrations(episodes, args.nominal, args.leader)
        except ValueError as e:
            raise UsageError(f"{args.dataset}: {e}") from None
        print(json.dumps(verdicts, indent=2))
    elif args.dataset_command == "import":
        from .data.importers import import_file

        column_map = dict(kv.split("=", 1) for kv in args.column_map.split(",")) if args.column_map else None
        episodes = [_dataset_error(import_file, p, n_joints=args.joints, column_map=column_map) for p in args.paths]
        info = _dataset_error(write_episodes, Path(args.out), episodes, force=args.force,
                              card={"title": "imported robot recordings", "sources": ", ".join(map(str, args.paths))})
        print(json.dumps({"dataset": args.out, "total_episodes": info.total_episodes, "fps": info.fps}, indent=2))
    elif args.dataset_command == "export":
        from .data.export import export_hdf5

        episodes = _dataset_error(load_dataset, args.dataset)
        out = Path(args.out)
        if out.exists() and not args.force:
            raise UsageError(f"--out {out} exists: choose another path or pass --force")
        print(json.dumps(export_hdf5(episodes, out, seed=args.seed), indent=2))
    return 0


TRAIN_SIZE_FLAGS = {"hidden": int, "layers": int, "fast": int, "slow": int, "tau_fast": float, "tau_slow": float,
                    "modules": int}
TRAIN_OPTIONS = ("ar", "upper_ar", "epochs", "upper_epochs", "lr", "batch_size", "upper_batch_size", "chunk",
                 "lower_chunk", "checkpoint_every", "val_fraction", "residual", "upper_residual", "upper_task_space",
                 "angle_weight",
                 "lower_angle_weight", "upper_hidden", "io_to_io", "upper_grid_phases", "goal_noise", "lower_goal_dip_mm",
                 "lower_goal_landing_dip_periods", "lower_input_noise", "upper_input_noise", "upper_velocity_noise",
                 "upper_torque_noise", "upper_time_warps", "upper_height_shifts_mm", "upper_height_shift_descent",
                 "upper_height_shift_plane_mm", "lower_height_shifts_mm", "upper_ensemble", "lower_ensemble",
                 *TRAIN_SIZE_FLAGS)


def _rates(text: str) -> list[float]:
    try:
        rates = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers such as 0.8,1.25") from None
    if any(r <= 0 for r in rates):
        raise argparse.ArgumentTypeError(f"{text!r}: speed factors must be > 0")
    return rates


def _heights_mm(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated heights in mm such as -12,12") from None


def cmd_train(args) -> int:
    from .data import load_dataset
    from .training import RunError
    from .training.runs import train_run

    settings = {}
    if args.config:
        try:
            settings = json.loads(Path(args.config).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise UsageError(f"--config {args.config}: {e}") from None
    pick = lambda name, default=None: getattr(args, name) if getattr(args, name) is not None else settings.get(name, default)  # noqa: E731
    model, scheme = pick("model"), pick("scheme", "f2fl")
    if model is None:
        raise UsageError("--model is required (lstm, mtrnn, cwrnn, fsrnn, prop1, prop2)")
    ar = pick("ar", 1)
    if ar < 1:
        raise UsageError(f"--ar {ar}: the autoregressive number must be an integer >= 1")
    if scheme == "f2l" and ar != 1:
        raise UsageError(f"--ar {ar} with --scheme f2l: F2L feeds nothing back (teacher forcing), so --ar must be 1")
    if model == "mtrnn" and scheme == "f2fl":
        raise UsageError("--model mtrnn --scheme f2fl: MTRNN needs equal input and output sizes; use f2l or fl2fl")
    for name in ("goal_noise", "lower_input_noise", "upper_input_noise", "upper_velocity_noise", "upper_torque_noise"):
        if (pick(name) or 0.0) < 0:
            raise UsageError(f"--{name.replace('_', '-')} {pick(name)}: a standard deviation must be >= 0")
    if (pick("lower_goal_dip_mm") or 0.0) < 0:
        raise UsageError(f"--lower-goal-dip-mm {pick('lower_goal_dip_mm')}: a depth must be >= 0 mm")
    if (pick("lower_goal_landing_dip_periods") or 0) < 0:
        raise UsageError(f"--lower-goal-landing-dip-periods {pick('lower_goal_landing_dip_periods')}: a number of "
                         "refresh periods must be >= 0")
    if pick("lower_goal_dip_mm") and pick("lower_goal_landing_dip_periods"):
        raise UsageError("--lower-goal-dip-mm with --lower-goal-landing-dip-periods: both lower the lower layer's "
                         "goals; choose one")
    for name, other in (("upper", "lower"), ("lower", "upper")):
        ensemble = pick(f"{name}_ensemble", 1)
        if not isinstance(ensemble, int) or ensemble < 1:
            raise UsageError(f"--{name}-ensemble {ensemble!r}: the number of {name} layers must be an integer >= 1")
        if ensemble > 1 and model not in ("prop1", "prop2"):
            raise UsageError(f"--{name}-ensemble applies to prop1 and prop2, not --model {model}")
        if ensemble > 1 and args.layer == other:
            raise UsageError(f"--{name}-ensemble with --layer {other}: the ensemble is of {name} layers (use "
                             f"--layer {name})")
    if pick("lower_ensemble", 1) > 1 and args.lower_from:
        raise UsageError("--lower-ensemble with --lower-from: the lower layers come from --lower-from's run")
    if args.layer and model not in ("prop1", "prop2"):
        raise UsageError(f"--layer applies to prop1 and prop2, not --model {model}")
    if args.lower_from and model not in ("prop1", "prop2"):
        raise UsageError("--lower-from applies to prop1 and prop2")
    episodes = _dataset_error(load_dataset, args.data)
    options = {k: pick(k) for k in TRAIN_OPTIONS}
    try:
        results = train_run(Path(args.out), episodes, model, scheme, options, args.seed, str(args.data), args.force,
                            not args.quiet, args.layer, args.lower_from and Path(args.lower_from), args.stop_after_epoch)
    except RunError as e:
        raise UsageError(str(e)) from None
    except (ValueError, TypeError) as e:
        raise UsageError(f"--data {args.data}: {e}") from None
    print(json.dumps(results if len(results) != 1 else next(iter(results.values())), indent=2))
    return 0


def cmd_tune(args) -> int:
    from .data import load_dataset
    from .training import TrainConfig
    from .training.tune import tune

    if args.ar < 1:
        raise UsageError(f"--ar {args.ar}: the autoregressive number must be an integer >= 1")
    if args.model == "mtrnn" and args.scheme == "f2fl":
        raise UsageError("--model mtrnn --scheme f2fl: MTRNN needs equal input and output sizes; use f2l or fl2fl")
    episodes = _dataset_error(load_dataset, args.data)
    cfg = TrainConfig(epochs=args.epochs, ar=args.ar, checkpoint_every=args.checkpoint_every, seed=args.seed,
                      batch_size=args.batch_size, chunk=args.chunk)
    name = args.study_name or f"{args.model}-{args.scheme}-ar{args.ar}"
    result = _dataset_error(tune, episodes, args.model, args.scheme, args.layer, cfg, args.trials, Path(args.out),
                            args.storage, name, not args.quiet)
    print(json.dumps(result, indent=2))
    return 0


def cmd_eval(args) -> int:
    from .control import preset
    from .evaluation.evaluate import evaluate
    from .runtime.autonomous import MAX_HORIZONTAL_LAG_MS, MAX_TANGENTIAL_FORCE_SCALE
    from .runtime.policy import PolicyError
    from .sim import PAPER_HEIGHT_RANGE_MM, TILT_RANGE_DEG, check_range

    if args.rejudge:
        return _rejudge(Path(args.run), Path(args.out))
    if (args.heights is None) == (args.tilts is None):
        raise UsageError("give exactly one of --heights MM,... and --tilts DEG,...")
    if not 0.0 <= args.horizontal_lag_ms <= MAX_HORIZONTAL_LAG_MS:
        raise UsageError(f"--horizontal-lag-ms {args.horizontal_lag_ms:g} is out of range: valid is 0 to "
                         f"{MAX_HORIZONTAL_LAG_MS:g} ms")
    if not 0.0 <= args.tangential_force_scale <= MAX_TANGENTIAL_FORCE_SCALE:
        raise UsageError(f"--tangential-force-scale {args.tangential_force_scale:g} is out of range: valid is 0 to "
                         f"{MAX_TANGENTIAL_FORCE_SCALE:g}")
    if args.tangential_force_scale != 1.0 and args.tilts is not None:
        raise UsageError("--tangential-force-scale is for writing (--heights); the tilted board keeps 1")
    if args.heights is not None:
        for h in args.heights:
            _checked("--heights", check_range, "--heights", h, PAPER_HEIGHT_RANGE_MM, "mm")
        conditions = [{"paper_height_mm": h} for h in args.heights]
    else:
        for a in args.tilts:
            _checked("--tilts", check_range, "--tilts", a, TILT_RANGE_DEG, "deg")
        conditions = [{"tilt_deg": a} for a in args.tilts]
    checkpoints = args.checkpoints or [args.checkpoint]
    trajectory = None
    if args.drive_lower_with:
        from .data import load_dataset
        episodes = _dataset_error(load_dataset, args.drive_lower_with, require_fps=1000)
        from .data.preprocess import decimate
        trajectory = decimate(episodes[0])[0][:, :3 * episodes[0].n_joints]  # the follower state at the model period
    out = Path(args.out)
    _fresh_output(out, args.force, ("eval_info.json",))
    try:
        result = evaluate(Path(args.run), conditions, args.trials, args.seed, out, preset(args.gains), checkpoints,
                          not args.hold, trajectory, not args.quiet, upper_checkpoint=args.upper_checkpoint,
                          upper_measure_every=args.upper_measure_every, goal_floor_mm=args.goal_floor_mm,
                          horizontal_lag_ms=args.horizontal_lag_ms, judged_texts=args.judged_texts,
                          tangential_force_scale=args.tangential_force_scale)
    except PolicyError as e:
        raise UsageError(str(e)) from None
    _print_evaluation(result)
    return 0


def _rejudge(run: Path, out: Path) -> int:
    from .evaluation.evaluate import rejudge
    from .runtime.policy import PolicyError

    if not (out / "eval_info.json").exists():
        raise UsageError(f"{out}: no eval_info.json to judge again (bil eval RUN --out {out} writes one)")
    try:
        _print_evaluation(rejudge(run, out))
    except PolicyError as e:
        raise UsageError(str(e)) from None
    return 0


def _print_evaluation(result: dict) -> None:
    print(json.dumps({"aggregated": result["aggregated"],
                      "per_condition": {k: {kk: v[kk] for kk in ("success_rate", "trials")} for k, v in result["per_condition"].items()}},
                     indent=2))


def cmd_dagger(args) -> int:
    from .control import preset
    from .evaluation.dagger import DaggerError, dagger
    from .runtime.policy import PolicyError

    for name in ("rounds", "rollouts", "epochs"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name} must be >= 1, got {getattr(args, name)}")
    try:
        log = dagger(Path(args.run), preset(args.gains), args.rounds, args.rollouts, args.epochs, args.seed,
                     Path(args.data) if args.data else None, args.label, not args.quiet)
    except (DaggerError, PolicyError) as e:
        raise UsageError(str(e)) from None
    print(json.dumps(log, indent=2))
    return 0


def cmd_pe(args) -> int:
    from .data import channel_names, load_dataset
    from .evaluation.pe import pe_figure_for_trial

    episodes = _dataset_error(load_dataset, args.data)
    trace = Path(args.trial)
    if not trace.exists():
        raise UsageError(f"--trial {trace}: no such file (an EVAL/episodes/*.parquet of bil eval)")
    names = channel_names(episodes[0].n_joints)
    wanted = args.channels.split(",")
    bad = [c for c in wanted if c not in names]
    if bad:
        raise UsageError(f"--channels {bad[0]!r} is not a channel; expected some of {', '.join(names)}")
    if not 0 <= args.episode < len(episodes):
        raise UsageError(f"--episode {args.episode}: the dataset has episodes 0 to {len(episodes) - 1}")
    summary = pe_figure_for_trial(episodes, args.episode, trace, wanted, Path(args.out), k=args.k, n=args.n,
                                  stride=args.stride, alpha=args.alpha, seed=args.seed)
    print(json.dumps(summary, indent=2))
    return 0


def cmd_serve(args) -> int:
    from .runtime.policy import PolicyError
    from .runtime.serve import PolicyServer

    try:
        server = PolicyServer(Path(args.run), args.host, args.port, args.checkpoint, args.watchdog_s)
    except (PolicyError, OSError) as e:
        raise UsageError(str(e)) from None
    print(f"serving {args.run} on {args.host}:{server.server_address[1]} (watchdog {args.watchdog_s:g} s)", file=sys.stderr)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


def cmd_sim_check(args) -> int:
    from .control import preset
    from .evaluation.sim_check import run_checks

    results = run_checks(preset(args.gains))
    print(json.dumps(results, indent=2))
    return 0 if results["passed"] else 1


def cmd_experiment(args) -> int:
    from .evaluation.experiment import ExperimentError, run_experiment
    from .evaluation.recipes import spelled_out
    from .runtime.policy import PolicyError
    from .training import RunError

    if args.train_budget_s is not None and not args.train_budget_s >= 0:
        raise UsageError(f"--train-budget-s {args.train_budget_s:g}: expected seconds >= 0 (0: no budget)")
    if args.lower_from and args.experiment != "write-xyz":
        raise UsageError("--lower-from applies to write-xyz (a write-abc run's Proposed II, e.g. ABC/runs/prop2-f2fl)")
    if args.lower_from and not (Path(args.lower_from) / "lower" / "metrics.json").exists():
        raise UsageError(f"--lower-from {args.lower_from}: no trained lower layer there (expected "
                         f"{Path(args.lower_from) / 'lower' / 'metrics.json'})")
    try:
        summary = run_experiment(args.experiment, args.preset, Path(args.out), args.seed, args.force, not args.quiet,
                                 args.gains, args.lower_from and Path(args.lower_from), args.tune,
                                 args.methods.split(",") if args.methods else None,
                                 [spelled_out(r) for r in args.recipes.split(",")] if args.recipes else None,
                                 args.trials, args.train_budget_s, args.epochs, workers=args.jobs,
                                 letters=args.letters)
    except (ExperimentError, RunError, PolicyError) as e:
        raise UsageError(str(e)) from None
    print(json.dumps({"report": str(Path(args.out) / "report.md"), "results": str(Path(args.out) / "results.json"),
                      "success_rate": {k: m["success_rate"] for k, m in summary["methods"].items()},
                      "train_seconds": {k: round(m["train_seconds"], 1) for k, m in summary["methods"].items()},
                      "wall_seconds": round(summary["wall_seconds"], 1)}, indent=2))
    return 0


def cmd_bench(args) -> int:
    from .benchmarks import run_benchmarks

    if args.train_cost:
        from .benchmarks.train_cost import COST_METHODS, training_cost
        from .data import load_dataset

        methods = args.methods.split(",")
        bad = [m for m in methods if m not in COST_METHODS]
        if bad:
            raise UsageError(f"--methods {bad[0]!r}: expected some of {', '.join(COST_METHODS)}")
        if not args.budget_s > 0:
            raise UsageError(f"--budget-s {args.budget_s}: must be > 0 seconds")
        episodes = _dataset_error(load_dataset, args.train_cost)
        print(json.dumps(training_cost(episodes, args.budget_s, args.seed, methods), indent=2))
        return 0
    results = run_benchmarks(seed=args.seed)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for key, value in results.items():
            print(f"{key}: {value}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .evaluation.recipes import FOUND_RECIPE, RUN_TIME_ROWS, recipes_help  # no torch or MuJoCo: help stays quick

    p = _Parser(
        prog="bil",
        description="Bilateral control-based imitation learning on a simulated 4ch teleoperation rig "
                    "(Hayashi, Sakaino, Tsuji, IEEE Access 2022).",
        epilog="Run `bil COMMAND --help` for a command's options.")
    p.add_argument("--version", action="version", version=f"bil {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    demo = sub.add_parser("demo", help="the scripted operator writes or wipes under 4ch bilateral control",
                          description="Run one demonstration on the simulated rig: the scripted operator moves the "
                                      "leader, the 4ch bilateral law makes the follower write (pen on paper) or wipe "
                                      "(eraser on a tilted board). Writes OUT/ink.png (the follower's ink over the "
                                      "target) and OUT/tracking.json (tracking figures and the judge's verdict).")
    demo.add_argument("--task", choices=("write", "wipe"), default="write", help="what the operator does (default write)")
    demo.add_argument("--text", default="B", help="capital letters A-Z to write (default B)")
    demo.add_argument("--paper-height-mm", type=float, help="height of the paper's surface above the table [mm]")
    demo.add_argument("--tilt-deg", type=float, help="board tilt for --task wipe [deg]")
    demo.add_argument("--repetitions", type=int, default=1, help="times the text or the wipe is repeated (default 1)")
    demo.add_argument("--gains", default="sim", choices=("sim", "paper"), help="controller gain preset (default sim)")
    demo.add_argument("--style", choices=("nominal", "random"), default="nominal",
                      help="the operator's style: nominal, or drawn from --seed like a person's variation")
    demo.add_argument("--duration-s", type=_positive("--duration-s"), default=None,
                      help="stop after this many simulated seconds (default: when the operator is done)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (style and noise; default 0)")
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--force", action="store_true", help="overwrite existing outputs in --out")
    demo.set_defaults(func=cmd_demo)

    col = sub.add_parser("collect", help="record demonstrations into a dataset (LeRobot v3.0 layout)",
                         description="Record demonstrations with the scripted operator under 4ch bilateral control. "
                                     "Each episode draws its own operator style (speed ±20 %%, letter scale ±10 %%, "
                                     "start offset ±3 mm, press force ±20 %%, low-pass path noise, tremor) from "
                                     "--seed. An existing dataset at --out is appended to; --force replaces it.")
    col.add_argument("--task", choices=("write", "wipe"), default="write")
    col.add_argument("--text", default="B", help="letters to write (default B)")
    col.add_argument("--heights", type=_floats("--heights"), help="paper heights [mm], e.g. 20,45,70")
    col.add_argument("--tilts", type=_floats("--tilts"), help="board tilts [deg], e.g. 0,10,20")
    col.add_argument("--repetitions", type=_positive_int, default=None,
                     help="repetitions per episode (default as in the paper: 4 for one letter, 3 for more, 2 wipes)")
    col.add_argument("--episodes-per-condition", type=_positive_int, default=1)
    col.add_argument("--gains", default="sim", choices=("sim", "paper"))
    col.add_argument("--sensor-noise-rad", type=float, default=0.0, help="encoder noise std [rad] (default 0)")
    col.add_argument("--seed", type=int, default=0)
    col.add_argument("--out", required=True, help="dataset folder")
    col.add_argument("--force", action="store_true", help="replace an existing dataset")
    col.add_argument("--quiet", action="store_true", help="no progress bar")
    col.add_argument("--jobs", type=_positive_int, default=1,
                     help="record on this many processes (default 1; the same episodes: each has its own seed)")
    col.add_argument("--dart-force-n", type=float, default=0.0,
                     help="Deviation (option): push the follower with a random force of this std [N] (< 2 Hz, in the "
                          "surface's plane) while the operator corrects, for recovery data (DART-style; default 0)")
    col.add_argument("--rest-s", type=float, default=None,
                     help="Deviation (option): how long the hand holds the pen still after the last lift [s] "
                          "(default 0.5), so that a model learns to stop when the task is done")
    col.add_argument("--first-descent-mm-s", type=float, default=None,
                     help="Deviation (option): the speed of the first descent, from the hover pose to the first "
                          "touch [mm/s] (default: the other descents' 25 mm/s); a slower one lets a model that "
                          "predicts 0.4 s ahead overshoot the unseen paper by less")
    col.add_argument("--passing-only", action="store_true",
                     help="Deviation (option): keep only demonstrations that pass the task's judge against the "
                          "operator's own strokes; a failed one (a lost stroke, a letter out of shape) is recorded "
                          "again with the next style drawn, up to 10 times, as an operator repeats it")
    col.add_argument("--direct-teaching", action="store_true",
                     help="the hand moves the follower itself (gravity compensation only, no leader): a trajectory "
                          "for --drive-lower-with (the paper's experiment 3)")
    col.set_defaults(func=cmd_collect)

    rep = sub.add_parser("replay", help="send a recorded leader trajectory to the follower (oracle policy)",
                         description="Replay episode K's recorded leader state (1 kHz) as the follower's command: "
                                     "`bilateral` sends angle, velocity and torque through the autonomous 4ch law; "
                                     "`position` sends angle and velocity only, with K_f = 0. Move the paper or tilt "
                                     "the board to see why the force channel matters.")
    rep.add_argument("dataset")
    rep.add_argument("--episode", type=int, default=0)
    rep.add_argument("--mode", choices=("bilateral", "position"), default="bilateral")
    rep.add_argument("--paper-height-mm", type=float, help="replay at this paper height (default: as recorded)")
    rep.add_argument("--tilt-deg", type=float, help="replay at this tilt (default: as recorded)")
    rep.add_argument("--gains", default="sim", choices=("sim", "paper"))
    rep.add_argument("--sweep", type=_floats("--sweep"), metavar="SHIFTS",
                     help="spec T4 table instead: every episode, both modes, each surface shift (mm or deg), "
                          "e.g. --sweep=-10,-5,0,5,10")
    rep.add_argument("--json", action="store_true", help="print one JSON object")
    rep.add_argument("--seed", type=int, default=0, help="unused: the replay is deterministic")
    rep.add_argument("--out", default="out/replay", help="folder for the ink PNG (default out/replay)")
    rep.set_defaults(func=cmd_replay)

    ds = sub.add_parser("dataset", help="inspect, plot, import and export datasets",
                        description="Inspect, plot, import and export datasets.")
    ds_sub = ds.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND", parser_class=_Parser, required=True)
    info = ds_sub.add_parser("info", help="episodes, conditions, durations, channel ranges (JSON)")
    info.add_argument("dataset")
    plot = ds_sub.add_parser("plot", help="leader and follower angle, velocity, torque per joint, and the ink trace")
    plot.add_argument("dataset")
    plot.add_argument("--episode", type=int, default=0)
    plot.add_argument("--out", help="PNG path (default DATASET/plots/episode-K.png)")
    jd = ds_sub.add_parser("judge", help="judge each simulated demonstration as a trial is judged (JSON per condition)",
                           description="Each demonstration's ink judged against the operator's own strokes (its "
                                       "style's size, slant and place), or with --nominal against the template a "
                                       "learned policy's trials are judged against: per condition, how many pass, "
                                       "the letters' median Hausdorff and each failure's reasons.")
    jd.add_argument("dataset")
    jd.add_argument("--nominal", action="store_true", help="against the nominal template, not the operator's strokes")
    jd.add_argument("--leader", action="store_true",
                    help="judge the leader's path (the tip where the leader's angles put the arm, pen down where the "
                         "follower's touches) instead of the follower's ink: the operator's drawing without the "
                         "teleoperation's tracking error")
    imp = ds_sub.add_parser("import", help="import CSV logs or TU/e MAT recordings (format from the suffix)",
                            description="Import real robots' logs into our dataset layout, keeping their sampling "
                                        "rate. CSV: one row per tick, columns time_s, follower_j1_pos, "
                                        "follower_j1_vel, follower_j1_torque, …, leader_j1_pos, … (rename with "
                                        "--column-map). MAT: the TU/e 1-DOF recordings (master = leader).")
    imp.add_argument("paths", nargs="+")
    imp.add_argument("--out", required=True)
    imp.add_argument("--joints", type=_positive_int, default=3, help="joints in a CSV log (default 3)")
    imp.add_argument("--column-map", help="ours=theirs pairs, e.g. time=t,follower.j1.pos=q_slave")
    imp.add_argument("--force", action="store_true")
    exp = ds_sub.add_parser("export", help="export to robomimic-style HDF5")
    exp.add_argument("dataset")
    exp.add_argument("--format", choices=("hdf5",), default="hdf5")
    exp.add_argument("--out", required=True)
    exp.add_argument("--force", action="store_true")
    for p_ in (info, plot, jd, imp, exp):
        p_.add_argument("--seed", type=int, default=0, help="random seed (export: the train/valid split)")
    ds.set_defaults(func=cmd_dataset)

    tr = sub.add_parser("train", help="train a model (any core, scheme, autoregressive number; or one layer)",
                        description="Train one model on a dataset: an LSTM, MTRNN, CW-RNN or FS-RNN with the F2L, "
                                    "FL2FL or F2FL scheme, or a layer of the paper's hierarchies (prop1, prop2). "
                                    "The run folder gets config.json, normaliser.json, checkpoints/ (every "
                                    "--checkpoint-every epochs, all kept), losses.csv, metrics.json and loss.png. "
                                    "Running the same command again resumes from the last checkpoint.")
    tr.add_argument("--data", required=True, help="dataset folder")
    tr.add_argument("--model", choices=("lstm", "mtrnn", "cwrnn", "fsrnn", "prop1", "prop2"))
    tr.add_argument("--scheme", choices=("f2l", "fl2fl", "f2fl"), default=None, help="default f2fl")
    tr.add_argument("--layer", choices=("upper", "lower"), help="train one layer of prop1/prop2 (default both)")
    tr.add_argument("--lower-from", help="reuse the lower layer of another prop run (RUN2)")
    tr.add_argument("--ar", type=int, default=None, help="autoregressive number N (default 1)")
    tr.add_argument("--upper-ar", type=int, default=None, help="N of the upper layer when both train (default --ar)")
    tr.add_argument("--epochs", type=_positive_int, default=None, help="default 100")
    tr.add_argument("--upper-epochs", type=_positive_int, default=None,
                    help="epochs of the upper layer when both train (default --epochs; the paper trains the upper "
                         "layer far longer: 40000 against 2400 epochs in experiment 2)")
    tr.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 3e-3)")
    tr.add_argument("--batch-size", type=_positive_int, default=None, help="sequences per batch (default 16)")
    tr.add_argument("--upper-batch-size", type=_positive_int, default=None,
                    help="sequences per batch of a hierarchy's upper layer (default --batch-size)")
    tr.add_argument("--chunk", type=_positive_int, default=None,
                    help="truncated-BPTT chunk in model steps: one Adam update per chunk, the state carried on "
                         "(default: back-propagate through each whole sequence)")
    tr.add_argument("--lower-chunk", type=_positive_int, default=None,
                    help="deviation from the paper (option): --chunk for a hierarchy's lower layer alone (100: "
                         "about 14 Adam updates per 28-s sequence of the writing B's instead of one)")
    tr.add_argument("--checkpoint-every", type=_positive_int, default=None, help="epochs (default 10)")
    tr.add_argument("--val-fraction", type=float, default=None, help="validation episodes share (default 0.2)")
    for flag, kind in TRAIN_SIZE_FLAGS.items():
        tr.add_argument(f"--{flag.replace('_', '-')}", type=kind, default=None,
                        help={"hidden": "node size (LSTM, CW-RNN, FS-RNN, lower layer)", "layers": "LSTM cells",
                              "fast": "MTRNN fast context units", "slow": "MTRNN slow context units",
                              "tau_fast": "MTRNN fast time constant", "tau_slow": "MTRNN slow time constant",
                              "modules": "CW-RNN modules"}[flag])
    tr.add_argument("--upper-hidden", type=int, default=None, help="node size of the upper layer")
    tr.add_argument("--angle-weight", type=float, default=None,
                    help="deviation from the paper (option): weight of the joint-angle targets in the training loss "
                         "(default 1, plain MSE)")
    tr.add_argument("--lower-angle-weight", type=float, default=None,
                    help="--angle-weight for a hierarchy's lower layer alone")
    tr.add_argument("--io-to-io", action="store_true", default=None,
                    help="MTRNN: connect the I/O units to themselves (the paper's table has I/O <- Fast only, so "
                         "the prediction at t sees the input only up to t-1)")
    tr.add_argument("--residual", action="store_true", default=None,
                    help="deviation from the paper (option): predict each target as the follower's present value "
                         "plus a learned change, with one normalisation range shared by leader and follower")
    tr.add_argument("--upper-residual", action="store_true", default=None,
                    help="deviation from the paper (option): --residual for a hierarchy's upper layer alone")
    tr.add_argument("--upper-task-space", action="store_true", default=None,
                    help="deviation from the paper (option, Proposed I on the 3-joint arm): the upper layer reads and "
                         "predicts the follower's tool tip (position, velocity, force along x, y, z) instead of its "
                         "joints, so that a letter is the same path at every paper height; its goals reach the lower "
                         "layer back in joint space")
    tr.add_argument("--upper-grid-phases", action="store_true", default=None,
                    help="deviation from the paper (option): train a hierarchy's upper layer on every phase of its "
                         "20- or 10-step grid (20 or 10 times the sequences), not only the grid that starts at step 0")
    tr.add_argument("--goal-noise", type=float, default=None, metavar="STD",
                    help="deviation from the paper (option): train a hierarchy's lower layer on its goals plus "
                         "Gaussian noise of this standard deviation (normalised units), one draw per refresh period, "
                         "so that it tolerates an upper layer's errors (default 0: the true goals)")
    tr.add_argument("--lower-goal-dip-mm", type=float, default=None, metavar="MM",
                    help="deviation from the paper (option, writing): train a hierarchy's lower layer with the goals "
                         "whose pen touches the paper moved down by a dip drawn per sequence, uniform up to MM, "
                         "targets unchanged, so that it presses rather than slides where an upper layer puts its "
                         "goals under the paper (default 0: the true goals)")
    tr.add_argument("--lower-goal-landing-dip-periods", type=int, default=None, metavar="K",
                    help="deviation from the paper (option, writing): train a hierarchy's lower layer with the goals "
                         "of the refresh period in which the pen first lands and of the K-1 after it moved down by a "
                         "share (uniform in 0-1, drawn per sequence) of a period's descent, fading over the K, "
                         "targets unchanged, as an upper layer that cannot see the paper sets them, up to 10 mm "
                         "under it (default 0: the true goals)")
    tr.add_argument("--lower-input-noise", type=float, default=None, metavar="STD",
                    help="deviation from the paper (option): Gaussian noise of this standard deviation (normalised "
                         "units) on a hierarchy's lower-layer state inputs in training (not its goals), targets "
                         "unchanged (default 0)")
    tr.add_argument("--upper-input-noise", type=float, default=None, metavar="STD",
                    help="deviation from the paper (option): Gaussian noise of this standard deviation (normalised "
                         "units) on a hierarchy's upper-layer inputs in training, targets unchanged (default 0)")
    tr.add_argument("--upper-velocity-noise", type=float, default=None, metavar="STD",
                    help="--upper-input-noise for the velocity inputs alone (default: --upper-input-noise)")
    tr.add_argument("--upper-torque-noise", type=float, default=None, metavar="STD",
                    help="--upper-input-noise for the torque inputs alone (default: --upper-input-noise)")
    tr.add_argument("--upper-time-warps", type=_rates, default=None, metavar="R,R,...",
                    help="deviation from the paper (option): also train a hierarchy's upper layer on each training "
                         "sequence replayed at these speed factors (e.g. 0.8,1.25), so that it reads where it is in "
                         "the task from the state, not from the time (default none)")
    tr.add_argument("--upper-height-shifts-mm", type=_heights_mm, default=None, metavar="MM,MM,...",
                    help="deviation from the paper (option): also train a hierarchy's upper layer on each training "
                         "sequence with both arms' tips moved up by these heights (e.g. -12,12; negative: down), joint "
                         "angles by the arm's kinematics, velocities and torques as recorded, so that it finds the "
                         "paper by touch rather than by the trained heights (default none)")
    tr.add_argument("--upper-height-shift-descent", action="store_true", default=None,
                    help="with --upper-height-shifts-mm: each shifted sequence starts from the hover pose, its "
                         "approach stretched to the new depth at about the demonstrations' speed, the shift growing "
                         "along it, as an episode at an untrained height starts (default: the whole sequence "
                         "shifted, hover pose included)")
    tr.add_argument("--upper-height-shift-plane-mm", type=float, default=None, metavar="MM",
                    help="with --upper-height-shifts-mm: each shifted sequence also moves along the paper by x and y "
                         "drawn uniformly within +-MM, so that the upper layer reads the height alike wherever the "
                         "pen is (default 0)")
    tr.add_argument("--lower-height-shifts-mm", type=_heights_mm, default=None, metavar="MM,MM,...",
                    help="deviation from the paper (option): also train a hierarchy's lower layer on each training "
                         "sequence with both arms' tips moved up by these heights (e.g. -6,6), the whole sequence "
                         "moved, velocities and torques as recorded, so that it writes between the trained heights "
                         "as at them (default none)")
    tr.add_argument("--upper-ensemble", type=int, default=None, metavar="K",
                    help="deviation from the paper (option): train K upper layers of a hierarchy alike at seeds "
                         "SEED ... SEED+K-1 (RUN/upper, RUN/upper-seed<S>); the policy averages their goals "
                         "(default 1)")
    tr.add_argument("--lower-ensemble", type=int, default=None, metavar="K",
                    help="deviation from the paper (option): train K lower layers of a hierarchy alike at seeds "
                         "SEED ... SEED+K-1 (RUN/lower, RUN/lower-seed<S>); the policy averages their commands "
                         "(default 1)")
    tr.add_argument("--config", help="JSON file with any of these options (flags win)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", required=True, help="run folder")
    tr.add_argument("--force", action="store_true", help="replace an existing run instead of resuming it")
    tr.add_argument("--quiet", action="store_true")
    tr.add_argument("--stop-after-epoch", type=_positive_int, default=None,
                    help="stop at the first checkpoint at or after this epoch (train in slices; run again to resume)")
    tr.set_defaults(func=cmd_train)

    tu = sub.add_parser("tune", help="Optuna search over a model's hyper-parameters",
                        description="Search node sizes, cells, modules and time constants with Optuna (TPE, median "
                                    "pruning). Objective: validation loss of free-running prediction. Workers that "
                                    "share --storage and --study-name cooperate and complete --trials in total.")
    tu.add_argument("--data", required=True)
    tu.add_argument("--model", required=True, choices=("lstm", "mtrnn", "cwrnn", "fsrnn", "prop1", "prop2"))
    tu.add_argument("--scheme", choices=("f2l", "fl2fl", "f2fl"), default="f2fl")
    tu.add_argument("--layer", choices=("upper", "lower"), help="for prop1/prop2 (default lower)")
    tu.add_argument("--ar", type=int, default=1)
    tu.add_argument("--epochs", type=_positive_int, default=30, help="epochs per trial (default 30)")
    tu.add_argument("--checkpoint-every", type=_positive_int, default=5, help="pruning checks (default every 5)")
    tu.add_argument("--batch-size", type=_positive_int, default=16)
    tu.add_argument("--chunk", type=_positive_int, default=None,
                    help="truncated-BPTT chunk in model steps (default: whole sequences, as bil train)")
    tu.add_argument("--trials", type=_positive_int, default=20, help="trials in the study, all workers together")
    tu.add_argument("--storage", help="SQLAlchemy URL (default sqlite:///OUT/study.db), e.g. postgresql://…")
    tu.add_argument("--study-name", help="default MODEL-SCHEME-arN")
    tu.add_argument("--seed", type=int, default=0)
    tu.add_argument("--out", required=True, help="folder for the trials' runs (and the default SQLite study)")
    tu.add_argument("--quiet", action="store_true")
    tu.set_defaults(func=cmd_tune)

    ev = sub.add_parser("eval", help="autonomous operation of a trained run, judged per condition",
                        description="The trained model drives the simulated follower (policy at 50 Hz, the "
                                    "autonomous 4ch law at 1 kHz with the predicted leader state as its command). Each "
                                    "trial's seed perturbs start pose, sensor noise, paper stiffness and friction. "
                                    "Writes OUT/eval_info.json, OUT/episodes/*.parquet and OUT/ink-<condition>.png.")
    ev.add_argument("run", help="a run folder of bil train")
    ev.add_argument("--heights", type=_floats("--heights"), help="paper heights [mm]")
    ev.add_argument("--tilts", type=_floats("--tilts"), help="board tilts [deg]")
    ev.add_argument("--trials", type=_positive_int, default=5)
    ev.add_argument("--checkpoint", type=int, default=None,
                    help="epoch of the checkpoint (a hierarchy's lower layer; default the last)")
    ev.add_argument("--upper-checkpoint", type=int, default=None,
                    help="epoch of a hierarchy's upper layer (default the last)")
    ev.add_argument("--upper-measure-every", type=int, default=1, metavar="N",
                    help="deviation from the paper (option): a hierarchy's upper layer reads the measured follower "
                         "state only at every N-th refresh and its own last prediction otherwise (default 1: always "
                         "measured, as in the paper)")
    ev.add_argument("--goal-floor-mm", type=float, default=None, metavar="MM",
                    help="deviation from the paper (option, Proposed I writing): while the follower's estimated tip "
                         "force says the pen touches, keep the lower layer's goal at most MM under the tip, as in "
                         "the demonstrations (default: the goal as the upper layer sets it, as in the paper)")
    ev.add_argument("--checkpoints", type=lambda s: [int(x) for x in s.split(",")], default=None,
                    help="several epochs: the share that succeed per condition, as the paper's tables")
    ev.add_argument("--drive-lower-with", help="a dataset whose first episode's follower state drives a hierarchy's "
                                               "lower layer in place of its upper layer (experiment 3)")
    ev.add_argument("--judged-texts", type=_positive_int, default=None, metavar="N",
                    help="a trial runs for its first N texts or wipes (and half of one more) and succeeds when they "
                         "pass (1: the paper's ABC and wiping tasks; bil experiment write-abc judges so, wipe not "
                         "yet; default: the demonstrations' whole length, every text or wipe judged)")
    ev.add_argument("--hold", action="store_true", help="hold the 50 Hz command instead of interpolating it")
    ev.add_argument("--horizontal-lag-ms", type=float, default=0.0, metavar="MS",
                    help="deviation from the paper (option): the angles sent put the tip where the prediction of MS "
                         "ms earlier put it horizontally, at the present prediction's height; velocities and torques "
                         "as predicted (default 0: the prediction as it is, as in the paper; 40 tightens the "
                         "follower's ink, see docs/closed-loop.md)")
    ev.add_argument("--tangential-force-scale", type=float, default=1.0, metavar="K",
                    help="deviation from the paper (option, writing): the predicted torque's tip force in the "
                         "paper's plane times K, its press as predicted (default 1: as in the paper; 0.7 puts "
                         "replayed demonstrations' ink at the leader path's size, see docs/closed-loop.md)")
    ev.add_argument("--gains", default="sim", choices=("sim", "paper", "stiff"),
                    help="the follower's gain preset in autonomous operation (default sim, as recorded; stiff: "
                         "deviation, omega_n 30 rad/s, the follower closer to the commanded path)")
    ev.add_argument("--rejudge", action="store_true",
                    help="run no trials: judge the ones already in --out again, from their saved traces, by this "
                         "version of the judge (each trial's watchdog kept); rewrites eval_info.json and the figures")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--out", required=True)
    ev.add_argument("--force", action="store_true")
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=cmd_eval)

    dg = sub.add_parser("dagger", help="deviation from the paper (option): refine a hierarchy's upper layer on "
                                       "its own closed-loop rollouts (DAgger)",
                        description="Each round rolls the trained policy out on the perturbed simulator at the "
                                    "trained conditions, labels every state its upper layer read with where the "
                                    "demonstration of that condition goes next (aligned by dynamic time warping on "
                                    "the joint angles), and fine-tunes RUN/upper on the demonstrations plus all "
                                    "rounds' rollouts. The lower layer is not touched. RUN/upper/dagger/rounds.json "
                                    "records each round; a killed run resumes. The upper layer must train at "
                                    "--upper-ar 1.")
    dg.add_argument("run", help="a Proposed I or II run folder of bil train")
    dg.add_argument("--data", help="the run's demonstrations (default: the folder it was trained on)")
    dg.add_argument("--rounds", type=int, default=3, help="rollout-and-fine-tune rounds (default 3)")
    dg.add_argument("--rollouts", type=int, default=4, help="perturbed rollouts per trained condition per round "
                                                            "(default 4)")
    dg.add_argument("--epochs", type=int, default=100, help="fine-tuning epochs per round (default 100)")
    dg.add_argument("--label", default="clock", choices=("clock", "progress", "ahead"),
                    help="the label of a visited state: the demonstration's state one upper period after its own "
                         "time (clock, default: the operator's plan runs on time), after the aligned point "
                         "(progress), or after the later of the two (ahead)")
    dg.add_argument("--gains", default="sim", choices=("sim", "paper"))
    dg.add_argument("--seed", type=int, default=0)
    dg.add_argument("--quiet", action="store_true")
    dg.set_defaults(func=cmd_dagger)

    pe = sub.add_parser("pe", help="PE divergence (RuLSIF on Hankel samples) of a run against the training data",
                        description="The paper's PE-divergence figure: at each time, the symmetric Pearson divergence "
                                    "between Hankel samples of an autonomous trial and of a training episode, per "
                                    "channel (RuLSIF, 5-fold CV of σ and λ; Liu's k = 10, n = 50, α = 0.01).")
    pe.add_argument("--trial", required=True, help="an EVAL/episodes/*.parquet written by bil eval")
    pe.add_argument("--data", required=True, help="the training dataset")
    pe.add_argument("--episode", type=int, default=0, help="the training episode to compare with")
    pe.add_argument("--channels", default="j1.pos,j1.vel,j1.torque")
    pe.add_argument("--k", type=_positive_int, default=10)
    pe.add_argument("--n", type=_positive_int, default=50)
    pe.add_argument("--stride", type=_positive_int, default=10)
    pe.add_argument("--alpha", type=float, default=0.01)
    pe.add_argument("--seed", type=int, default=0)
    pe.add_argument("--out", default="out/pe.png")
    pe.set_defaults(func=cmd_pe)

    sv = sub.add_parser("serve", help="the policy server a real robot's real-time loop talks to (TCP)",
                        description="Serve a trained run over TCP: the robot's loop sends its follower state every "
                                    "20 ms and receives the leader command. Messages (little-endian): R = reset; "
                                    "S + uint32 t + float64[3·joints] = state; replies C + float64[3·joints], "
                                    "E + uint16 n + text = error, X = stop (no state within --watchdog-s). See "
                                    "runtime/serve.py and examples/serve_client.py.")
    sv.add_argument("run")
    sv.add_argument("--host", default="127.0.0.1")
    sv.add_argument("--port", type=int, default=8765)
    sv.add_argument("--checkpoint", type=int, default=None)
    sv.add_argument("--watchdog-s", type=float, default=0.1, help="silence before the server says stop (default 0.1)")
    sv.add_argument("--seed", type=int, default=0, help="unused: serving is deterministic")
    sv.set_defaults(func=cmd_serve)

    sim = sub.add_parser("sim", help="simulator checks", description="Checks of the simulated rig.")
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", parser_class=_Parser)
    check = sim_sub.add_parser("check", help="acceptance tests T1, T2, T3, T5, T6 of the sim spec",
                               description="Run the simulator's acceptance tests (spec-bilateral-sim §10) and print "
                                           "one JSON object with each test's figures and `passed`. Exit 0 only if "
                                           "all pass.")
    check.add_argument("--gains", default="sim", choices=("sim", "paper"), help="gain preset (default sim)")
    check.add_argument("--seed", type=int, default=0, help="random seed (the checks are deterministic; default 0)")
    check.set_defaults(func=cmd_sim_check)

    ex = sub.add_parser("experiment", help="one of the paper's four experiments end to end (collect, train, eval, report)",
                        description="Collect demonstrations at the paper's trained conditions (paper heights 70, 45, "
                                    "20 mm; tilts 0, 10, 20 deg), train every method of the paper's tables, evaluate "
                                    "each at the trained and held-out conditions (60, 35 mm; 5, 15 deg) with perturbed "
                                    "trials, and write OUT/report.md, OUT/results.json and OUT/figures/. Presets: quick "
                                    "(<= 15 min on 2 cores; Proposed I, LSTM AR 1 and 20, CW-RNN), standard (meant "
                                    "for <= 60 min; the paper's main rows, one scheme each), paper (the paper's data "
                                    "and model sizes). Running the same command again continues an interrupted "
                                    "experiment where it stopped.")
    ex.add_argument("experiment", choices=("write-b", "write-abc", "write-xyz", "wipe"))
    ex.add_argument("--preset", choices=("quick", "standard", "paper"), default="quick")
    ex.add_argument("--out", required=True, help="experiment folder")
    ex.add_argument("--seed", type=int, default=0)
    ex.add_argument("--gains", choices=("sim", "paper"), default="sim", help="controller gain preset")
    ex.add_argument("--tune", action="store_true", help="search each method's sizes with Optuna before training")
    ex.add_argument("--lower-from", help="write-xyz: reuse this write-abc Proposed II run instead of training one")
    ex.add_argument("--methods", help="only these methods, by key (e.g. prop1-f2fl,lstm-f2fl-ar20)")
    ex.add_argument("--trials", type=_positive_int, default=None,
                    help="perturbed trials per condition and checkpoint (default the preset's: quick 3, write-b's "
                         "quick 10, standard 10, paper 1 at each of its 5 checkpoints)")
    ex.add_argument("--epochs", type=_positive_int, default=None,
                    help="epochs of the flat models and of a hierarchy's lower layer (default the preset's: quick 30, "
                         "standard 150, paper 300); with --train-budget-s, e.g. to give the baselines the "
                         "hierarchy's training time")
    ex.add_argument("--letters", type=_positive_int, default=None, metavar="N",
                    help="writing: letters per demonstration, rounded to whole texts, at least one (default the "
                         "preset's: quick 2, i.e. two B's or one ABC; standard and paper the paper's files, 4 B's or "
                         "3 ABC's; e.g. 6: two ABC's)")
    ex.add_argument("--train-budget-s", type=float, default=None, metavar="S",
                    help="training seconds per layer (each upper layer of an ensemble has its own); a method still "
                         "short of its epochs stops after the batch that spends it, keeping that part of an epoch as "
                         "its last checkpoint, and is reported so (default the "
                         "preset's: quick 300, standard 300, paper 200; 0: none)")
    ex.add_argument("--recipes", default=None, metavar="R,R,...",
                    help=("run each method under each of these recipes (the ablation; default: every method under "
                          f"paper, and in the writing experiments the hierarchies also under {FOUND_RECIPE}, the best "
                          f"found so far, and Proposed I under it +{' and +'.join(RUN_TIME_ROWS)}): "
                          f"{recipes_help()}; or combinations such as upper-noise+measure-every-5, R+goal-floor (R: the "
                          "found recipe, as the reports write it); results are keyed <method>+<recipe>").replace("%", "%%"))
    ex.add_argument("--jobs", type=_positive_int, default=2,
                    help="train and evaluate this many runs or layers at once (a hierarchy's lower layer and "
                         "each upper layer apart; a method is evaluated once trained), each on its own process with "
                         "one torch thread (default 2; the same numbers as 1, which does one after another)")
    ex.add_argument("--force", action="store_true", help="replace a folder that holds another experiment")
    ex.add_argument("--quiet", action="store_true")
    ex.set_defaults(func=cmd_experiment)

    bench = sub.add_parser("bench", help="benchmarks: simulator speed, training throughput, inference latency",
                           description="Measure the pipeline's hot paths on one core: sim_realtime_factor, "
                                       "train_steps_per_s per core, policy_step_p99_ms, serve_roundtrip_p99_ms. "
                                       "With --train-cost DATASET instead: the training time of Proposed I (both "
                                       "layers), MTRNN and CW-RNN to one stopping rule on that dataset (the paper's "
                                       "ABC set: 30 episodes), and Proposed I's share of each baseline's time.")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--train-cost", metavar="DATASET", help="measure training cost to the stopping rule on DATASET")
    bench.add_argument("--budget-s", type=float, default=3600.0,
                       help="--train-cost: training seconds per layer before extrapolating (default 3600)")
    bench.add_argument("--methods", default="prop1-f2fl,mtrnn-f2l,cwrnn-f2fl", help="--train-cost: methods to time")
    bench.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    bench.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        (parser if args.command is None else parser._subparsers._group_actions[0].choices[args.command]).print_help()
        return 2
    keep_freed_memory()  # training's activations reused in the heap, not fresh pages at every step
    try:
        return args.func(args)
    except UsageError as e:
        print(f"bil {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
