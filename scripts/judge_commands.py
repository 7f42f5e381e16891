"""Each writing trial of a `bil eval` folder judged twice: the follower's ink (as the evaluation judged it) and the
commanded path, the tip where the policy's leader commands put the arm (forward kinematics of the commanded angles,
pen down where the follower's touches). A trial whose commanded path passes and whose ink fails was lost by the
follower's tracking of good commands, not by the policy; `bil dataset judge --leader` is the same split for
demonstrations. Per height also each path's strokes against the template's (median length ratio): the follower
draws larger than it is commanded (docs/closed-loop.md, "Command timing").

    python scripts/judge_commands.py EVAL_DIR [EVAL_DIR ...]
"""

import argparse
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from closed_loop_goals import column, worst_hausdorff_mm  # scripts/ is on the path when run as `python scripts/...`

from bilateral_il.evaluation.evaluate import judge, run_task, trial_task
from bilateral_il.sim import forward


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dirs", nargs="+", type=Path, help="`bil eval` output folders (eval_info.json, episodes/)")
    args = ap.parse_args()
    for eval_dir in args.eval_dirs:
        info = json.loads((eval_dir / "eval_info.json").read_text())
        task_info = run_task(Path(info["run"]))
        if task_info["kind"] != "write":
            raise SystemExit(f"{eval_dir}: a wiping run; this script judges writing")
        rows: dict[float, list] = {}
        for path in sorted((eval_dir / "episodes").glob("*.parquet")):
            table = pq.read_table(path)
            meta = json.loads(table.schema.metadata[b"meta"])
            strokes = [np.asarray(s) for s in json.loads(table.schema.metadata[b"strokes_m"])]
            task = trial_task(task_info, meta["condition"])
            force = column(table, "normal_force_n").reshape(-1)
            verdicts = [judge(task, {"tip_pos_m": tip, "normal_force_n": force}, strokes, info.get("judged_texts"))
                        for tip in (column(table, "tip_pos_m"), forward(column(table, "action")[:, 0::3]))]
            worst = [worst_hausdorff_mm(v) for v in verdicts]
            size = [np.median([r for letter in v["letters"] if letter.get("deciding", True)
                               for r in letter["length_ratios"] if r is not None] or [np.nan]) for v in verdicts]
            rows.setdefault(meta["condition"]["paper_height_mm"], []).append([v["success"] for v in verdicts] + worst
                                                                            + size)
        print(eval_dir)
        for height in sorted(rows, reverse=True):
            r = np.array(rows[height], float)
            print(f"  {height:g} mm: ink passes {int(r[:, 0].sum())} of {len(r)}, the commanded path {int(r[:, 1].sum())}; "
                  f"worst letter's Hausdorff (median) ink {np.nanmedian(r[:, 2]):.2f} mm, "
                  f"commanded {np.nanmedian(r[:, 3]):.2f} mm; "
                  f"strokes {np.nanmedian(r[:, 4]):.2f}x the template's in ink, {np.nanmedian(r[:, 5]):.2f}x commanded")
        r = np.concatenate([np.array(v, float) for v in rows.values()])
        lost = r[:, 0] == 0
        print(f"  trials whose ink fails: {int(lost.sum())}, whose commanded path passes: {int(r[lost, 1].sum())}")


if __name__ == "__main__":
    main()
