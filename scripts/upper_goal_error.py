"""How far a hierarchy's upper layer misplaces its goals, teacher-forced, on demonstrations it was not trained on:
the RMS error (and the mean, its bias) of the goal's tip height, and the RMS of its horizontal error, in mm, per
paper height. A quick check of whether an upper layer generalises to held-out heights before any closed loop.

    python scripts/upper_goal_error.py RUN DATA [DATA ...]     # DATA: datasets of `bil collect`, any heights
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from bilateral_il.data import load_dataset
from bilateral_il.data.preprocess import decimate
from bilateral_il.runtime.policy import load_layer
from bilateral_il.sim import forward


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a Proposed I run folder (RUN/upper)")
    ap.add_argument("data", nargs="+", help="datasets to score on")
    args = ap.parse_args()
    model, norm, config = load_layer(Path(args.run) / "upper")
    grid, n3 = config["grid"], 3 * model.config.n_joints
    if model.config.scheme != "upper1":
        raise SystemExit(f"{args.run}: a Proposed I upper layer is needed, this one is {model.config.scheme}")
    errors: dict[float, list] = {}
    for path in args.data:
        for ep in load_dataset(Path(path)):
            s = decimate(ep)[0][::grid]
            x = torch.as_tensor(norm.normalise(s)[:, list(model.scheme.inputs)], dtype=torch.float32)[None]
            with torch.no_grad():
                y, _, _ = model.unroll(x, model.init_state(1), 0, 1)
            full = np.zeros((len(s), s.shape[1]))
            full[:, :y.shape[2]] = y[0].numpy()
            goal_tip = forward(norm.denormalise(full)[:-1, 0:n3:3])  # F̂(t + grid) → tip
            true_tip = forward(s[1:, 0:n3:3])
            errors.setdefault(ep.meta["condition"]["paper_height_mm"], []).append(1000 * (goal_tip - true_tip))
    for height in sorted(errors, reverse=True):
        e = np.concatenate(errors[height])
        print(f"{height:g} mm: height RMS {np.sqrt(np.mean(e[:, 2] ** 2)):.1f} (bias {e[:, 2].mean():+.1f}), "
              f"horizontal RMS {np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1))):.1f}")


if __name__ == "__main__":
    main()
