"""Retrain the upper layers of an experiment's recipe run with other training settings, beside a copy of its lower
layer, without the preset's time budget: the exploratory protocol of DEVELOPERS.md ("Held-out heights").

    python scripts/upper_variant.py EXP DST '{"upper_input_noise": 0.05}' [--members 0,1]
    bil eval DST --heights 20,35,45,60,70 --trials 10 --checkpoint 30 --seed 0 --out DST-eval

EXP: a `bil experiment write-b` folder; its recipe run (the method key with "+") gives the settings, data and
lower layer. The JSON overrides the settings by their flag names (as in results.json's `settings`). --members
trains some of the ensemble's upper layers (two processes can share the work); each is what `bil experiment`
would train with these settings, at its own seed.
"""

import argparse
import json
import os
import shutil
from pathlib import Path

import torch

from bilateral_il.data import load_dataset
from bilateral_il.evaluation.experiment import EXPERIMENTS, Preset, recipe_settings
from bilateral_il.evaluation.recipes import recipe
from bilateral_il.memory import keep_freed_memory
from bilateral_il.training.runs import layer_names, train_run, write_hierarchy_manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("exp", type=Path, help="a bil experiment folder")
    ap.add_argument("dst", type=Path, help="the new run folder")
    ap.add_argument("overrides", type=json.loads, help="settings to change, as JSON")
    ap.add_argument("--members", help="which upper layers of the ensemble, e.g. 0,1 (default all)")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as bil experiment's processes
    keep_freed_memory()
    request = json.loads((args.exp / "experiment.json").read_text())
    if request.get("tune"):
        raise SystemExit(f"{args.exp}: tuned with --tune; this script retrains with the preset's sizes only")
    experiment, preset = EXPERIMENTS[request["experiment"]], Preset(**request["preset_settings"])
    runs = [r for r in (args.exp / "runs").iterdir() if "+" in r.name and r.name.startswith("prop")]
    if len(runs) != 1:
        raise SystemExit(f"{args.exp}/runs: expected one hierarchy run under a recipe, found {[r.name for r in runs]}")
    src = runs[0]
    key, recipe_name = src.name.split("+", 1)
    method = next(m for m in experiment.methods("all") if m.key == key)
    settings = recipe_settings(method, experiment, preset, recipe(recipe_name)) | {"max_train_seconds": None} | \
        args.overrides
    data = json.loads((src / "upper" / "config.json").read_text())["data"]
    names = layer_names(settings, request["seed"], "upper")
    members = range(len(names)) if args.members is None else [int(k) for k in args.members.split(",")]
    if not (args.dst / "lower").exists():
        staging = args.dst / f"lower.copying-{os.getpid()}"  # two processes may start at once
        shutil.copytree(src / "lower", staging)
        try:
            staging.rename(args.dst / "lower")
        except OSError:
            shutil.rmtree(staging)
    episodes = load_dataset(data)
    for k in members:
        train_run(args.dst, episodes, method.model, method.scheme, settings, request["seed"], data, progress=False,
                  layer="upper", member=k)
        print(f"{args.dst / names[k]}: trained")
    if all((args.dst / name / "metrics.json").exists() for name in names):  # bil eval reads whole ensembles only
        write_hierarchy_manifest(args.dst, method.model, method.scheme, uppers=names)


if __name__ == "__main__":
    main()
