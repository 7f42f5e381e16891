"""How far a hierarchy's upper layer misplaces its goals, teacher-forced, on demonstrations it was not trained on:
the RMS error (and the mean, its bias) of the goal's tip height, the bias where the pen touches the paper, and the
RMS of its horizontal error, in mm, per paper height. A quick check of whether an upper layer generalises to
held-out heights before any closed loop. An ensemble's goals are averaged, as the policy does. With --plane-mm
the demonstrations are first moved along the paper (both arms, through the kinematics), as if written elsewhere:
an upper layer should read the paper's height alike wherever the pen is.

    python scripts/upper_goal_error.py RUN DATA [DATA ...] [--plane-mm 15,0]   # DATA: datasets of `bil collect`
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from bilateral_il.data import load_dataset
from bilateral_il.data.preprocess import decimate
from bilateral_il.runtime.policy import load_layer
from bilateral_il.training.runs import layer_dirs
from bilateral_il.sim import forward
from bilateral_il.training.data import height_shifted


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a Proposed I run folder (RUN/upper, or an ensemble's RUN/upper-seed<S>)")
    ap.add_argument("data", nargs="+", help="datasets to score on")
    ap.add_argument("--plane-mm", default="0,0", help="move the demonstrations by X,Y mm along the paper first")
    args = ap.parse_args()
    plane = tuple(float(v) for v in args.plane_mm.split(","))
    if len(plane) != 2:
        raise SystemExit(f"--plane-mm {args.plane_mm!r}: expected X,Y in mm, e.g. 15,0")
    run = Path(args.run)
    manifest = json.loads((run / "config.json").read_text()) if (run / "config.json").exists() else {}
    layers = [load_layer(run / d) for d in layer_dirs(manifest, "upper")]
    if any(model.config.scheme != "upper1" for model, _, _ in layers):
        raise SystemExit(f"{args.run}: a Proposed I upper layer is needed")
    grid, n3 = layers[0][2]["grid"], 3 * layers[0][0].config.n_joints  # an ensemble's members share both
    errors: dict[float, list] = {}
    for path in args.data:
        for ep in load_dataset(Path(path)):
            s = decimate(ep)[0][::grid]
            if plane != (0.0, 0.0):
                s = height_shifted(s, 0.0, n3 // 3, plane_mm=plane)
            goals = []
            for model, norm, _ in layers:
                x = torch.as_tensor(norm.normalise(s)[:, list(model.scheme.inputs)], dtype=torch.float32)[None]
                with torch.no_grad():
                    y, _, _ = model.unroll(x, model.init_state(1), 0, 1)
                full = np.zeros((len(s), s.shape[1]))
                full[:, :y.shape[2]] = y[0].numpy()
                goals.append(forward(norm.denormalise(full)[:-1, 0:n3:3]))  # F̂(t + grid) → tip
            true_tip = forward(s[1:, 0:n3:3])
            touching = true_tip[:, 2] <= true_tip[:, 2].min() + 1e-3  # within 1 mm of the paper
            error = 1000 * (np.mean(goals, axis=0) - true_tip)
            errors.setdefault(ep.meta["condition"]["paper_height_mm"], []).append((error, touching))
    for height in sorted(errors, reverse=True):
        e = np.concatenate([e for e, _ in errors[height]])
        touch = np.concatenate([t for _, t in errors[height]])
        print(f"{height:g} mm: height RMS {np.sqrt(np.mean(e[:, 2] ** 2)):.1f} (bias {e[:, 2].mean():+.1f}, "
              f"{e[touch, 2].mean():+.1f} where the pen touches), "
              f"horizontal RMS {np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))):.1f}")


if __name__ == "__main__":
    main()
