"""Where a Proposed I policy put its goals in closed loop: each writing trial of a `bil eval` folder replayed through
its policy on the follower states it recorded (the policy is deterministic, so this gives back the goals it set),
and the goal's tip height against the paper while the pen was down, in mm: the median, and the lowest over the
first stroke. A goal under the paper makes the pen slide along it as the arm presses (a stroke that starts with a
hook, too long); one above it presses too lightly. Also the ink's extent along the paper (x and y, pen down)
over that of the goals set for the same steps: above 1, letters drawn larger than their goals; and how far ahead
of the pen the goals were set against how far the pen got in the period (the tempo).

    python scripts/closed_loop_goals.py EVAL_DIR [--plot OUT.png --trials 20-trial04,45-trial02]
"""

import argparse
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from bilateral_il.data.preprocess import MODEL_PERIOD_S
from bilateral_il.runtime.autonomous import TICKS_PER_STEP
from bilateral_il.runtime.policy import Policy

PEN_DOWN_N = 0.05
AT_STEPS = slice(TICKS_PER_STEP - 1, None, TICKS_PER_STEP)  # a 1 kHz column at the model steps: each step's last tick


def worst_hausdorff_mm(verdict: dict) -> float:
    """A writing verdict's largest letter Hausdorff; a letter without ink has none (None) and counts as missing."""
    return max((letter["hausdorff_mm"] for letter in verdict["letters"]
                if letter["hausdorff_mm"] is not None and letter.get("deciding", True)), default=np.nan)


def column(table, name: str) -> np.ndarray:
    values = table.column(name).combine_chunks()
    values = values.flatten() if hasattr(values, "flatten") else values
    return np.asarray(values.to_numpy(), float).reshape(table.num_rows, -1)


def replay(policy: Policy, follower: np.ndarray, leader: np.ndarray) -> tuple[np.ndarray, float]:
    """The goal's tip (steps, 3) [m] at each model step (the step-t state is the one recorded after step t-1), and
    the largest difference between the commands given again and those recorded (the last tick of each step holds
    the step's command; float32 storage leaves about 1e-3)."""
    policy.reset()
    tips, mismatch = [], 0.0
    for t in range(len(follower) // TICKS_PER_STEP):
        command = policy.step(follower[0] if t == 0 else follower[TICKS_PER_STEP * t - 1], t)
        mismatch = max(mismatch, float(np.abs(command - leader[TICKS_PER_STEP * t + TICKS_PER_STEP - 1]).max()))
        tips.append(policy.goal_tip())  # the goal as set
    return np.array(tips), mismatch


def demo_pace(dataset: Path, period: int) -> None:
    """Per paper height, the median distance along the paper the demonstrations' pen covers in one goal period
    while it is down: the lead a goal F(t + period) has over the pen in the data."""
    from bilateral_il.data import load_dataset

    pace: dict = {}
    for e in load_dataset(dataset):
        tip, force = e.sim["tip_pos"][AT_STEPS], e.sim["normal_force"][AT_STEPS]
        down = force[period:] > PEN_DOWN_N
        pace.setdefault(e.meta["condition"]["paper_height_mm"], []).append(
            1000 * np.median(np.linalg.norm(tip[period:, :2] - tip[:-period, :2], axis=1)[down]))
    for height in sorted(pace, reverse=True):
        print(f"{height:g} mm, {len(pace[height])} demonstrations of {dataset}: the pen {np.median(pace[height]):.1f} "
              "mm on in a period (median)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path, help="a `bil eval` output folder (eval_info.json, episodes/)")
    ap.add_argument("--plot", type=Path, help="a PNG of tip and goal against time for the trials of --trials")
    ap.add_argument("--trials", default="", help="trial names for --plot, e.g. 20-trial04,45-trial02")
    ap.add_argument("--demos", type=Path, help="a dataset (bil collect): how far its pen got in a period, per height, "
                    "the pace the goals' lead compares with")
    args = ap.parse_args()
    info_path = args.eval_dir / "eval_info.json"
    if not info_path.exists():
        raise SystemExit(f"{args.eval_dir}: not a bil eval folder (no eval_info.json)")
    info = json.loads(info_path.read_text())
    success = {(e["condition"].get("paper_height_mm"), tuple(e["seed"]), e["checkpoint"]): e["success"]
               for e in info["per_episode"]}
    policies: dict = {}
    rows, plotted = [], {}
    for path in sorted((args.eval_dir / "episodes").glob("*.parquet")):
        table = pq.read_table(path)
        meta = json.loads(table.schema.metadata[b"meta"])
        height = meta["condition"].get("paper_height_mm")
        if height is None:
            raise SystemExit(f"{path}: not a writing trial (no paper_height_mm in its condition)")
        ckpt = meta["checkpoint"]
        if ckpt not in policies:
            policy = Policy(Path(info["run"]), ckpt, upper_checkpoint=info["upper_checkpoint"],
                            upper_measure_every=info["upper_measure_every"], goal_floor_mm=info.get("goal_floor_mm"))
            if policy.goal is None or policy.goal.kind != "state" or not policy.uppers:
                raise SystemExit(f"{info['run']}: a Proposed I run is needed (its goals are follower states)")
            policies[ckpt] = policy
        goal, mismatch = replay(policies[ckpt], column(table, "observation.state"), column(table, "action"))
        # the goal set at step t is F̂(t + period): compare it with the paper where the pen is down then
        ahead = policies[ckpt].goal.period
        down = column(table, "normal_force_n")[AT_STEPS, 0][ahead:len(goal)] > PEN_DOWN_N
        offset_mm = 1000 * goal[:len(down), 2] - height
        tips = column(table, "tip_pos_m")[AT_STEPS]
        now, tip = tips[:len(down)], tips[ahead:ahead + len(down)]  # at the refresh, and a period later
        ok = success[(height, tuple(meta["seed"]), ckpt)]
        if down.any():
            start = int(np.argmax(down))
            end = start + int(np.argmin(down[start:])) if not down[start:].all() else len(down)  # the first lift
            # how far the ink spreads along the paper against the goals set for those steps: > 1, letters too big
            # for goals of the right size (the lower layer's doing); about 1, goals that were too big themselves
            spread = np.ptp(tip[down, :2], axis=0) / np.ptp(goal[:len(down)][down, :2], axis=0)
            # how far ahead of the pen each goal was set, and how far the pen got in that period: the tempo
            lead = 1000 * np.median(np.linalg.norm(goal[:len(down)][down, :2] - now[down, :2], axis=1))
            travel = 1000 * np.median(np.linalg.norm(tip[down, :2] - now[down, :2], axis=1))
            rows.append((height, ok, float(np.median(offset_mm[down])), float(offset_mm[start:end].min()),
                         *spread.tolist(), lead, travel))
        else:
            rows.append((height, ok, *[np.nan] * 6))
        name = path.stem.split("-epoch")[0]
        print(f"{name}: {'pass' if ok else 'fail'}, goal above the paper while the pen is down: median "
              f"{rows[-1][2]:+.1f} mm, lowest in the first stroke {rows[-1][3]:+.1f} mm; ink's extent / its goals' "
              f"x {rows[-1][4]:.2f}, y {rows[-1][5]:.2f}; goals set {rows[-1][6]:.1f} mm ahead of the pen, which "
              f"got {rows[-1][7]:.1f} mm a period later (commands given again within {mismatch:.1e} of those "
              "recorded)")
        if name in args.trials.split(","):
            plotted[name] = (column(table, "tip_pos_m"), goal, ahead)
    for height in sorted({r[0] for r in rows}, reverse=True):
        for ok in (True, False):
            sel = [r for r in rows if r[0] == height and r[1] == ok]
            if sel:
                print(f"{height:g} mm, {len(sel)} {'passing' if ok else 'failing'}: median goal above the paper "
                      f"{np.median([r[2] for r in sel]):+.1f} mm, lowest in the first stroke "
                      f"{np.median([r[3] for r in sel]):+.1f} mm, ink's extent / its goals' x "
                      f"{np.median([r[4] for r in sel]):.2f}, y {np.median([r[5] for r in sel]):.2f}, goals "
                      f"{np.median([r[6] for r in sel]):.1f} mm ahead, the pen {np.median([r[7] for r in sel]):.1f} "
                      "mm on (medians over trials)")
    if args.demos:
        demo_pace(args.demos, next(iter(policies.values())).goal.period)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
        for name, (tip, goal, ahead) in plotted.items():
            for i, ax in enumerate(axes):
                line, = ax.plot(np.arange(len(tip)) / 1000, 1000 * tip[:, i], label=f"{name} tip")
                # F̂(t + period) is where the follower should be a period later: drawn there
                ax.step((np.arange(len(goal)) + ahead) * MODEL_PERIOD_S, 1000 * goal[:, i], "--", where="post",
                        color=line.get_color(), label=f"{name} goal")
        for ax, label in zip(axes, ("x [mm]", "y [mm]", "z [mm]")):
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=80)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
