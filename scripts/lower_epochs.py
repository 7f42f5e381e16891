"""How a hierarchy's closed-loop success moves with its lower layer's epoch: retrain the lower layer of a `bil
experiment` run (every member of a lower ensemble; the same data, settings and seeds: the same weights, epoch by
epoch) with a checkpoint every few epochs and no time budget, beside a copy of the run's upper layers, then evaluate
every checkpoint on the same trials, at each upper-layer epoch asked for, under `bil experiment`'s run-time rows
(RUN_TIME_ROWS: the goal floor with the horizontal lag, and with the tangential force scale).

    python scripts/lower_epochs.py out/write-b-quick-lag "prop1-f2fl+upper-ar1+...+upper-e75" out/lower-epochs \
        --upper-checkpoints 300,180

Prints, per upper epoch and run-time row, the trials that pass per lower epoch and height, and their sums at the
trained and held-out heights. Resumes: a finished training or evaluation is read back.
"""

import argparse
import json
import shutil
from pathlib import Path

from bilateral_il.control import preset
from bilateral_il.data import load_dataset
from bilateral_il.evaluation.evaluate import evaluate
from bilateral_il.evaluation.experiment import train_as_a_worker
from bilateral_il.evaluation.recipes import RUN_TIME_ROWS, recipe
from bilateral_il.training.runs import layer_dirs, train_run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", type=Path, help="a bil experiment folder (results.json)")
    ap.add_argument("key", help="the hierarchy's key in results.json's methods")
    ap.add_argument("out", type=Path)
    ap.add_argument("--every", type=int, default=2, help="a lower-layer checkpoint every this many epochs")
    ap.add_argument("--checkpoints", default="20,22,24,26,28,30", help="lower-layer epochs evaluated")
    ap.add_argument("--upper-checkpoints", default="", help="upper-layer epochs (default: the last)")
    ap.add_argument("--heights", default="70,60,45,35,20", help="paper heights [mm], in the order trials are drawn")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=None,
                    help="retrain the lower layer this far only (default the run's planned epochs; no learning-rate "
                         "schedule, so the weights are the same epoch by epoch)")
    args = ap.parse_args()
    train_as_a_worker()

    results = json.loads((args.experiment / "results.json").read_text())
    method, seed = results["methods"][args.key], results["seed"]
    source, run = Path(method["run_dir"]), args.out / "run"
    manifest, lower_cfg = (json.loads((source / d / "config.json").read_text()) for d in ("", "lower"))
    if not all((run / lower / "metrics.json").exists() for lower in layer_dirs(manifest, "lower")):
        shutil.rmtree(run, ignore_errors=True)
        run.mkdir(parents=True)
        shutil.copy(source / "config.json", run / "config.json")
        for upper in source.glob("upper*"):
            shutil.copytree(upper, run / upper.name)
        settings = method["settings"] | {"checkpoint_every": args.every, "max_train_seconds": None}
        settings |= {"epochs": args.epochs} if args.epochs else {}
        data = Path(lower_cfg["data"])
        train_run(run, load_dataset(data), manifest["model"], manifest["scheme"], settings, seed, str(data),
                  layer="lower")

    conditions = [{"paper_height_mm": float(h)} for h in args.heights.split(",")]
    trained = {float(c) for c in results["conditions"]["trained"]}
    checkpoints = [int(c) for c in args.checkpoints.split(",")]
    uppers = [int(u) for u in args.upper_checkpoints.split(",")] if args.upper_checkpoints else [None]
    rows = {name: recipe(name).run_time(manifest["model"]) for name in RUN_TIME_ROWS}
    for upper in uppers:
        for row, run_time in rows.items():
            folder = args.out / f"eval-u{upper or 'last'}-{row}"
            info = json.loads((folder / "eval_info.json").read_text()) if (folder / "eval_info.json").exists() else \
                evaluate(run, conditions, args.trials, seed, folder, preset(results["gains"]), checkpoints,
                         upper_checkpoint=upper, progress=False, **run_time)
            print(f"upper epoch {upper or 'last'}, {row}: trials passed of {args.trials} per lower epoch")
            sums = [0, 0]
            for ckpt in checkpoints:
                passed = {c["paper_height_mm"]: sum(e["success"] for e in info["per_episode"]
                                                    if e["checkpoint"] == ckpt and e["condition"] == c)
                          for c in conditions}
                sums[0] += sum(n for h, n in passed.items() if h in trained)
                sums[1] += sum(n for h, n in passed.items() if h not in trained)
                print(f"  lower {ckpt:3d}: " + "  ".join(f"{h:g} mm {n}" for h, n in passed.items()))
            each = len(checkpoints) * args.trials
            print(f"  trained heights {sums[0]} of {each * len(trained & {c['paper_height_mm'] for c in conditions})}, "
                  f"held out {sums[1]} of {each * sum(c['paper_height_mm'] not in trained for c in conditions)}")


if __name__ == "__main__":
    main()
