"""Demonstrations replayed as a policy sends its commands (the leader state of the next model period, interpolated
over its 20 ms) with the tip's horizontal command lagging by each of --lags-ms (`bil eval --horizontal-lag-ms`)
and, without a lag, the commanded torque's tip force in the paper's plane scaled by each of --tangential-force-scales
(`bil eval --tangential-force-scale`): the ink's letters judged against the nominal template and against the
operator's own strokes, and the ink's size against the leader's path (the least-squares scale about their centroids
while the pen touches, 4 Hz low-passed).

    python scripts/command_timing.py DATASET [--episodes 0,4,8] [--lags-ms 0,20,40,60] [--tangential-force-scales 0.7,0]
"""

import argparse

import numpy as np
from closed_loop_goals import worst_hausdorff_mm  # scripts/ is on the path when run as `python scripts/...`
from scipy.signal import butter, filtfilt

from bilateral_il.control import preset
from bilateral_il.data import load_dataset
from bilateral_il.evaluation.evaluate import judge, trial_task
from bilateral_il.operator import make_operator
from bilateral_il.runtime.autonomous import run_autonomous
from bilateral_il.runtime.policy import OraclePolicy
from bilateral_il.sim import SceneConfig, forward

TOUCH_N = 0.12  # the pen touches above this normal force (the policy's contact threshold)


def ink_scale(tip: np.ndarray, command_tip: np.ndarray, force: np.ndarray) -> float:
    """The scale s that best maps the command's path onto the ink about their centroids, while the pen touches."""
    b, a = butter(2, 4.0 / 500.0)  # 4 Hz at 1 kHz: the letters' shape, not the tremor
    down = force > TOUCH_N
    ink, cmd = (filtfilt(b, a, p[:, :2], axis=0)[down] for p in (tip, command_tip))
    ink, cmd = ink - ink.mean(0), cmd - cmd.mean(0)
    return float((ink * cmd).sum() / (cmd * cmd).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", help="a simulated writing dataset (bil collect)")
    ap.add_argument("--episodes", default="0", help="episode indices, e.g. 0,4,8")
    ap.add_argument("--lags-ms", default="0,20,40,60")
    ap.add_argument("--tangential-force-scales", default="", help="e.g. 0.5,0.7,0 (default: none)")
    args = ap.parse_args()
    episodes, gains = load_dataset(args.dataset), preset("sim")
    for i in (int(e) for e in args.episodes.split(",")):
        ep = episodes[i]
        if ep.meta.get("task_kind") != "write":
            raise SystemExit(f"{args.dataset}: episode {i} is not a simulated writing demonstration")
        task = trial_task({"kind": "write", "text": ep.meta.get("text"), "repetitions": ep.meta.get("repetitions")},
                          ep.meta["condition"])
        own, nominal = [np.asarray(s) for s in ep.meta["strokes_m"]], make_operator(task, np.zeros(3))[1]
        leader_tip = forward(ep.leader[:, 0::3])
        rows = [("recorded", {"tip_pos_m": np.asarray(ep.sim["tip_pos"]),
                              "normal_force_n": np.asarray(ep.sim["normal_force"]).reshape(-1)})]
        shapes = [(f"lag {x} ms", {"horizontal_lag_ms": float(x)}) for x in args.lags_ms.split(",") if x] + \
            [(f"tangential x{x}", {"tangential_force_scale": float(x)})
             for x in args.tangential_force_scales.split(",") if x]
        for label, shape in shapes:
            arrays, reason = run_autonomous(OraclePolicy(ep.leader), SceneConfig(**ep.meta["condition"]), gains,
                                            ep.view("follower", "pos")[0], ep.duration_s, **shape)
            rows.append((label + (f" ({reason})" if reason else ""), arrays))
        print(f"episode {i} at {ep.meta['condition']}:")
        for label, arrays in rows:
            n = min(len(arrays["normal_force_n"]), len(leader_tip))
            scale = ink_scale(arrays["tip_pos_m"][:n], leader_tip[:n], arrays["normal_force_n"][:n])
            worst = [worst_hausdorff_mm(judge(task, arrays, s)) for s in (nominal, own)]
            print(f"  {label:>12}: ink/leader scale {scale:.3f}; worst letter's Hausdorff against the template "
                  f"{worst[0]:.2f} mm, against the operator's strokes {worst[1]:.2f} mm")


if __name__ == "__main__":
    main()
