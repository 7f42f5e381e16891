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


def cmd_sim_check(args) -> int:
    from .control import preset
    from .evaluation.sim_check import run_checks

    results = run_checks(preset(args.gains))
    print(json.dumps(results, indent=2))
    return 0 if results["passed"] else 1


def cmd_bench(args) -> int:
    from .benchmarks import run_benchmarks

    results = run_benchmarks(seed=args.seed)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for key, value in results.items():
            print(f"{key}: {value}")
    return 0


def build_parser() -> argparse.ArgumentParser:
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

    sim = sub.add_parser("sim", help="simulator checks", description="Checks of the simulated rig.")
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", parser_class=_Parser)
    check = sim_sub.add_parser("check", help="acceptance tests T1, T2, T3, T5, T6 of the sim spec",
                               description="Run the simulator's acceptance tests (spec-bilateral-sim §10) and print "
                                           "one JSON object with each test's figures and `passed`. Exit 0 only if "
                                           "all pass.")
    check.add_argument("--gains", default="sim", choices=("sim", "paper"), help="gain preset (default sim)")
    check.add_argument("--seed", type=int, default=0, help="random seed (the checks are deterministic; default 0)")
    check.set_defaults(func=cmd_sim_check)

    bench = sub.add_parser("bench", help="benchmarks (simulator speed, ...)",
                           description="Measure the speed of the pipeline's hot paths on one core.")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    bench.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        (parser if args.command is None else parser._subparsers._group_actions[0].choices[args.command]).print_help()
        return 2
    try:
        return args.func(args)
    except UsageError as e:
        print(f"bil {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
