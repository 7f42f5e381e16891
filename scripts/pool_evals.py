"""Successes of one or more `bil eval` folders (or `bil experiment`'s DIR/eval/<method>), per condition and pooled:
the sums behind the closed-loop tables (docs/closed-loop.md), e.g. "214 of 250 over seeds 0-4".

    python scripts/pool_evals.py out/gfL180-seed0 out/gfL180-seed1 ...

Per folder: trials that succeed per condition (highest first) and letters that pass, then the pooled counts and the
median Hausdorff of the letters (writing) over all folders.
"""

import argparse
import json
from pathlib import Path

import numpy as np


def load(folder: Path) -> list[dict]:
    path = folder / "eval_info.json"
    if not path.exists():
        raise SystemExit(f"{folder}: not a bil eval folder (no eval_info.json)")
    return json.loads(path.read_text())["per_episode"]


def condition(episode: dict) -> float:
    (value,) = episode["condition"].values()  # paper_height_mm or tilt_deg
    return float(value)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", type=Path, nargs="+", help="bil eval output folders (eval_info.json)")
    args = ap.parse_args()
    pooled: dict[float, list[int]] = {}
    hausdorff = []
    for folder in args.folders:
        per: dict[float, list[int]] = {}
        for e in load(folder):
            counts = per.setdefault(condition(e), [0, 0, 0, 0])  # trials passed, trials, letters passed, letters
            counts[0] += bool(e["success"])
            counts[1] += 1
            letters = [x for x in (e.get("judge") or {}).get("letters", []) if x.get("deciding", True)]
            counts[2] += sum(bool(x["success"]) for x in letters)
            counts[3] += len(letters)
            hausdorff += [x["hausdorff_mm"] for x in letters if x.get("hausdorff_mm") is not None]  # None: no ink
        conditions = sorted(per, reverse=True)
        for c in conditions:
            pooled.setdefault(c, [0, 0, 0, 0])
            pooled[c] = [a + b for a, b in zip(pooled[c], per[c])]
        passed, total = sum(per[c][0] for c in conditions), sum(per[c][1] for c in conditions)
        print(f"{folder}: {' / '.join(str(per[c][0]) for c in conditions)} at {' / '.join(f'{c:g}' for c in conditions)} "
              f"({passed} of {total}); letters {', '.join(str(per[c][2]) for c in conditions)}")
    conditions = sorted(pooled, reverse=True)
    passed, total = sum(pooled[c][0] for c in conditions), sum(pooled[c][1] for c in conditions)
    print(f"pooled over {len(args.folders)}: " + ", ".join(f"{c:g}: {pooled[c][0]} of {pooled[c][1]}" for c in conditions)
          + f"; {passed} of {total} trials" + (f", median Hausdorff {np.median(hausdorff):.1f} mm" if hausdorff else ""))


if __name__ == "__main__":
    main()
