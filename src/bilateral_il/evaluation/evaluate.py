"""`bil eval`: autonomous operation of a trained run per condition, judged; eval_info.json as LeRobot writes it
(per_episode, aggregated.pc_success) plus per_condition, every trial's trace as parquet, ink PNGs per condition."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from ..control import Gains
from ..io import atomic_path, write_json
from ..operator import OperatorStyle, Task, make_operator
from ..operator.plan import WIPE_DIRECTIONS_DEG, writing_letters
from ..runtime.autonomous import Perturbation, run_autonomous
from ..runtime.policy import Policy, PolicyError
from ..sim import forward, inverse
from ..tasks import JUDGE_VERSION, judge_wiping, judge_writing
from .plots import ink_figure


def run_task(run: Path) -> dict:
    if not (Path(run) / "config.json").exists():
        raise PolicyError(f"{run}: not a run folder of bil train (no config.json)")
    manifest = json.loads((Path(run) / "config.json").read_text())
    layer = Path(run) / ("lower" if manifest.get("kind") == "hierarchy" else "")
    info = json.loads((layer / "config.json").read_text()).get("task", {})
    if info.get("kind") not in ("write", "wipe"):
        raise PolicyError(f"{run}: trained on data without a simulated writing or wiping task; nothing to judge")
    return info


def trial_task(info: dict, condition: dict) -> Task:
    """The task a trial of `info`'s run (run_task) performs at this condition."""
    return Task(info["kind"], info.get("text") or "B", info.get("repetitions") or 1, **condition)


def condition_key(condition: dict) -> str:
    return f"{next(iter(condition.values())):g}"


def _stroke_counts(task: Task) -> list[tuple[str, int]]:
    """Each letter a writing task writes, in order, with its number of strokes."""
    return [(c, len(s)) for c, s in writing_letters(task.text, task.repetitions, OperatorStyle())]


def letters_of(task: Task, strokes: list[np.ndarray]) -> list[tuple[str, list[np.ndarray]]]:
    """Group a writing task's template strokes by letter, in writing order."""
    out, i = [], 0
    for c, n in _stroke_counts(task):
        out.append((c, strokes[i:i + n]))
        i += n
    return out


def judge(task: Task, arrays: dict, strokes: list[np.ndarray], judged_texts: int | None = None) -> dict:
    """Against these template strokes: the nominal ones for a learned policy, a demonstration's own for its replay.
    `judged_texts`: the texts (wipes) at the start of the run that decide success (None: all it writes or wipes)."""
    uvw = task.frame.to_surface(arrays["tip_pos_m"])
    if task.kind == "write":
        deciding = None if judged_texts is None else judged_texts * len(task.text)
        return judge_writing(uvw, arrays["normal_force_n"], letters_of(task, strokes), deciding_letters=deciding)
    deciding = None if judged_texts is None else judged_texts * len(WIPE_DIRECTIONS_DEG)
    return judge_wiping(uvw[:, :2], arrays["normal_force_n"], strokes, deciding_directions=deciding)


def demonstration_verdict(episode, nominal: bool = False, leader: bool = False) -> dict:
    """A simulated demonstration judged like a trial: against the operator's own strokes (its style's size, slant
    and place), or with `nominal` against the template a learned policy's trials are judged against. `leader`: the
    leader's path instead of the follower's ink, the tip where the leader's angles put the arm (pen down where the
    follower's touches), which tells the operator's drawing from the teleoperation's tracking."""
    meta = episode.meta
    if meta.get("task_kind") not in ("write", "wipe") or "tip_pos" not in episode.sim:
        raise ValueError("only simulated writing or wiping demonstrations can be judged (this episode has no "
                         "task_kind or no observation.sim.tip_pos)")
    task = trial_task({"kind": meta["task_kind"], "text": meta.get("text"), "repetitions": meta.get("repetitions")},
                      meta["condition"])  # a demonstration is judged as a trial of its task
    strokes = make_operator(task, np.zeros(3))[1] if nominal else [np.asarray(s) for s in meta["strokes_m"]]
    arrays = {"tip_pos_m": forward(episode.leader[:, 0::3]) if leader else np.asarray(episode.sim["tip_pos"]),
              "normal_force_n": np.asarray(episode.sim["normal_force"]).reshape(-1)}
    return judge(task, arrays, strokes)


def demonstration_failure(episode) -> str | None:
    """Why a recorded demonstration fails the judge against the operator's own strokes, or None if it passes: the
    check of `bil collect --passing-only`."""
    verdict = demonstration_verdict(episode)
    return None if verdict["success"] else "; ".join(verdict["reasons"])


def judge_demonstrations(episodes: list, nominal: bool = False, leader: bool = False) -> dict:
    """`bil dataset judge`: per condition, how many demonstrations pass, their letters' median and largest Hausdorff
    and range of sizes (writing), and each failure's reasons (`leader`: of the leader's path, see
    demonstration_verdict)."""
    out: dict = {}
    for i, episode in enumerate(episodes):
        verdict = demonstration_verdict(episode, nominal, leader)
        row = out.setdefault(condition_key(episode.meta["condition"]), {"demonstrations": 0, "passing": 0,
                                                                         "hausdorff_mm": [], "size": [], "failing": []})
        row["demonstrations"] += 1
        row["passing"] += verdict["success"]
        fitted = [letter for letter in verdict.get("letters", []) if letter["size"]]  # letters with ink
        row["hausdorff_mm"] += [letter["hausdorff_mm"] for letter in fitted]
        row["size"] += [letter["size"] for letter in fitted]
        if not verdict["success"]:
            row["failing"].append({"episode": i, "reasons": verdict["reasons"]})
    for row in out.values():
        hausdorff, size = row.pop("hausdorff_mm"), row.pop("size")
        if hausdorff:
            row["median_hausdorff_mm"] = round(float(np.median(hausdorff)), 2)
            row["max_hausdorff_mm"] = round(float(np.max(hausdorff)), 2)
        if size:
            row["size_range"] = [round(float(np.min(size)), 3), round(float(np.max(size)), 3)]
    return out


TRIAL_MARGIN_TEXTS = 0.5
"""A trial runs for its judged texts' share of the demonstrations' mean length and half a text more, and those texts
decide it (by default every text of a file; what it writes after them does not decide). The demonstrations' own
lengths vary with the operator's speed (±20 %, spec §7.3): write-b's standard ones are 37.5-46.3 s around their
mean of 43.8 s, so a trial as long as the mean, as whole-file trials were until session 38, cut a policy as slow
as the slower demonstrations in its last stroke (at seed 2, 5 of the 6 failures at 20 mm with the force scale).
The demonstrations' first ABC ends at 31-32 % of their file, so a policy up to about 10 s late is judged on all of
it."""


def trial(policy, info: dict, condition: dict, rng: np.random.Generator, gains: Gains, interpolate: bool = True,
          horizontal_lag_ms: float = 0.0, judged_texts: int | None = None, tangential_force_scale: float = 1.0):
    """One perturbed autonomous trial of `info`'s task (run_task) at this condition, judged: (task, arrays,
    strokes, watchdog reason or None, verdict); verdict["success"] is False also when the watchdog stopped it."""
    task = trial_task(info, condition)
    operator, strokes = make_operator(task, np.zeros(3))
    q0 = inverse(operator.start_position_m)
    judged = _judged(task, judged_texts)
    duration_s = info["duration_s"] * (judged + TRIAL_MARGIN_TEXTS) / task.repetitions
    arrays, reason = run_autonomous(policy, task.scene, gains, q0, duration_s, Perturbation.sample(rng), rng,
                                    interpolate, horizontal_lag_ms, tangential_force_scale)
    return task, arrays, strokes, reason, _verdict(task, arrays, strokes, reason, judged)


def _judged(task: Task, judged_texts: int | None) -> int:
    """The texts (wipes) that decide a trial: judged_texts, or every one of a demonstration file's."""
    return task.repetitions if judged_texts is None else judged_texts


def _verdict(task: Task, arrays: dict, strokes: list[np.ndarray], watchdog: str | None,
             judged_texts: int | None) -> dict:
    """The judge's verdict on a trial; a trial the watchdog stopped fails, with its reason first."""
    verdict = judge(task, arrays, strokes, judged_texts)
    verdict["success"] = bool(verdict["success"] and watchdog is None)
    if watchdog:
        verdict["reasons"] = [f"watchdog: {watchdog}"] + verdict["reasons"]
    return verdict


def _deciding_part(arrays: dict, strokes: list[np.ndarray], verdict: dict):
    """A trial's trace up to where its deciding letters' last pen-down segment (its deciding directions' last
    contact span) ends, and their template strokes."""
    n_strokes = sum(letter["expected_segments"] for letter in verdict["letters"] if letter["deciding"]) \
        if "letters" in verdict else len(verdict["coverage"])
    stop = verdict["deciding_stop_tick"] or len(arrays["tip_pos_m"])
    return {k: v[:stop] for k, v in arrays.items()}, strokes[:n_strokes]


def _write_trace(path: Path, arrays: dict, strokes: list[np.ndarray], meta: dict) -> None:
    table = pa.table({"tip_pos_m": pa.FixedSizeListArray.from_arrays(pa.array(arrays["tip_pos_m"].ravel()), 3),
                      "normal_force_n": pa.array(arrays["normal_force_n"]),
                      "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(arrays["follower"].ravel()), 9),
                      "action": pa.FixedSizeListArray.from_arrays(pa.array(arrays["leader"].ravel()), 9)})
    table = table.replace_schema_metadata({"strokes_m": json.dumps([s.tolist() for s in strokes]),
                                           "meta": json.dumps(meta)})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def _read_trace(path: Path) -> tuple[dict, list[np.ndarray]]:
    """What _write_trace wrote that the judge and the ink figure read: (arrays, template strokes)."""
    table = pq.read_table(path, columns=["tip_pos_m", "normal_force_n"])
    strokes = [np.asarray(s) for s in json.loads(table.schema.metadata[b"strokes_m"])]
    tip = table.column("tip_pos_m").combine_chunks()
    return {"tip_pos_m": tip.flatten().to_numpy().reshape(-1, 3),
            "normal_force_n": table.column("normal_force_n").to_numpy()}, strokes


def _trace_name(condition: dict, k: int, checkpoint: int | None) -> str:
    """A trial's trace file under episodes/: the condition, the trial's number there, the checkpoint."""
    epoch = "" if checkpoint is None else f"-epoch{checkpoint}"
    return f"{condition_key(condition)}-trial{k:02d}{epoch}.parquet"


def evaluate(run: Path, conditions: list[dict], trials: int, seed: int, out: Path, gains: Gains,
             checkpoints: list[int | None] = (None,), interpolate: bool = True, drive_lower_with: np.ndarray | None = None,
             progress: bool = True, task: dict | None = None, upper_checkpoint: int | None = None,
             upper_measure_every: int = 1, checkpoints_of: str = "lower",
             goal_floor_mm: float | None = None, horizontal_lag_ms: float = 0.0,
             judged_texts: int | None = None, tangential_force_scale: float = 1.0) -> dict:
    """`task` overrides what the run was trained on (text, repetitions, duration_s): e.g. XYZ written by a lower
    layer trained on ABC and driven by a direct-teaching trajectory (the paper's experiment 3). `checkpoints` are
    epochs of the flat model or lower layer, or with checkpoints_of="upper" of a hierarchy's upper layer (the
    paper's selection for its hierarchies), the lower layer then at its last epoch. `judged_texts`: a writing
    trial writes (wipes) and is judged on its first so many texts (wipes; the paper's ABC and wiping tasks: 1);
    None: every text of a demonstration file. Either way it runs half a text longer (TRIAL_MARGIN_TEXTS)."""
    info = run_task(run) | (task or {})
    unit = "texts" if info["kind"] == "write" else "wipes"
    if judged_texts is not None:
        reps = info.get("repetitions") or 1
        if not 1 <= judged_texts <= reps:
            raise PolicyError(f"{run}: {judged_texts} judged {unit}; expected 1 to the {reps} its trials {info['kind']}")
    of_upper = checkpoints_of == "upper"
    policies = {c: Policy(run, None if of_upper else c, drive_lower_with, c if of_upper else upper_checkpoint,
                          upper_measure_every, goal_floor_mm)
                for c in checkpoints}  # fail early if a checkpoint is missing
    out = Path(out)
    per_episode = []
    children = np.random.SeedSequence(seed).spawn(len(conditions) * trials)
    jobs = [(c, cond, k) for c in checkpoints for cond in conditions for k in range(trials)]
    bar = tqdm(jobs, desc="eval", unit="trial", disable=not progress)
    traces: dict[str, list] = {}
    successes = 0
    for i, (ckpt, cond, k) in enumerate(bar):
        trial_index = conditions.index(cond) * trials + k
        rng = np.random.default_rng(children[trial_index])
        performed, arrays, strokes, reason, verdict = trial(policies[ckpt], info, cond, rng, gains, interpolate,
                                                            horizontal_lag_ms, judged_texts, tangential_force_scale)
        successes += verdict["success"]
        entry = {"episode_ix": i, "condition": cond, "checkpoint": ckpt, "seed": [seed, trial_index],
                 "success": verdict["success"], "watchdog": reason, "judge": verdict}
        per_episode.append(entry)
        _write_trace(out / "episodes" / _trace_name(cond, k, ckpt), arrays, strokes,
                     {k_: entry[k_] for k_ in ("condition", "seed", "checkpoint")})
        traces.setdefault(condition_key(cond), []).append(_shown(performed, arrays, strokes, verdict))
        bar.set_postfix(success=f"{successes}/{i + 1}")
    _ink_figures(out, run, traces, judged_texts)
    result = {"per_episode": per_episode, **_summary(per_episode, conditions, checkpoints), "run": str(run),
              "task": task, "trials": trials, "judge_version": JUDGE_VERSION, "trial_margin_texts": TRIAL_MARGIN_TEXTS,
              "checkpoints": list(checkpoints),
              "upper_checkpoint": upper_checkpoint, "upper_measure_every": upper_measure_every,
              "checkpoints_of": checkpoints_of, "goal_floor_mm": goal_floor_mm, "judged_texts": judged_texts,
              "interpolate": interpolate, "horizontal_lag_ms": horizontal_lag_ms,
              "tangential_force_scale": tangential_force_scale, "gains": asdict(gains)}
    write_json(out / "eval_info.json", result)
    return result


def rejudge(run: Path, out: Path, task: dict | None = None) -> dict:
    """The evaluation in `out` (of `run`, with evaluate's `task`; None: the one it saved) judged again by this
    JUDGE_VERSION from its saved traces, each trial's watchdog kept: what a change of the judge needs instead of
    running the trials again. Rewrites eval_info.json and the ink figures."""
    out = Path(out)
    result = json.loads((out / "eval_info.json").read_text())
    task = result.get("task") if task is None else task
    info = run_task(run) | (task or {})
    conditions = [v["condition"] for v in result["per_condition"].values()]
    per_checkpoint = next(iter(result["per_condition"].values()))["trials"] // len(result["checkpoints"])
    trials = result.get("trials") or per_checkpoint  # written before "trials" was
    traces: dict[str, list] = {}
    for entry in result["per_episode"]:
        path = out / "episodes" / _trace_name(entry["condition"], entry["seed"][1] % trials, entry["checkpoint"])
        if not path.exists():
            raise PolicyError(f"{path}: a trial's trace is missing, so {out} cannot be judged again; run its trials "
                              "again instead")
        arrays, strokes = _read_trace(path)
        performed = trial_task(info, entry["condition"])
        if performed.kind == "write" and len(strokes) != sum(n for _, n in _stroke_counts(performed)):
            raise PolicyError(f"{path}: its {len(strokes)} template strokes are not those of {performed.text!r} "
                              f"written {performed.repetitions} times; an evaluation of another text than the run's "
                              "(bil experiment write-xyz) is judged again by its experiment")
        entry["judge"] = _verdict(performed, arrays, strokes, entry["watchdog"],
                                  _judged(performed, result["judged_texts"]))
        entry["success"] = entry["judge"]["success"]
        traces.setdefault(condition_key(entry["condition"]), []).append(
            _shown(performed, arrays, strokes, entry["judge"]))
    _ink_figures(out, run, traces, result["judged_texts"])
    result |= _summary(result["per_episode"], conditions, result["checkpoints"]) | \
        {"task": task, "trials": trials, "judge_version": JUDGE_VERSION}
    write_json(out / "eval_info.json", result)
    return result


def _summary(per_episode: list[dict], conditions: list[dict], checkpoints: list) -> dict:
    """eval_info's "aggregated" and "per_condition" (with more than one checkpoint, the paper's share of them that
    succeed)."""
    per_condition = {}
    for cond in conditions:
        rows = [e for e in per_episode if e["condition"] == cond]
        per_condition[condition_key(cond)] = {"success_rate": float(np.mean([e["success"] for e in rows])),
                                              "trials": len(rows), "condition": cond}
        if len(checkpoints) > 1:
            per_condition[condition_key(cond)]["per_checkpoint"] = {
                str(c): float(np.mean([e["success"] for e in rows if e["checkpoint"] == c])) for c in checkpoints}
    successes = sum(e["success"] for e in per_episode)
    return {"aggregated": {"pc_success": 100.0 * successes / max(len(per_episode), 1), "n_episodes": len(per_episode)},
            "per_condition": per_condition}


def _shown(task: Task, arrays: dict, strokes: list[np.ndarray], verdict: dict) -> tuple:
    """What a trial's ink figure shows: (task, its tip and force, template strokes, verdict) of what was judged,
    the deciding part and its templates."""
    arrays, strokes = _deciding_part({k: arrays[k] for k in ("tip_pos_m", "normal_force_n")}, strokes, verdict)
    return task, arrays, strokes, verdict


def _ink_figures(out: Path, run: Path, traces: dict[str, list], judged_texts: int | None) -> None:
    """ink-<condition>.png: every trial of a condition on one figure (_shown), titled with how many succeed."""
    for key, runs in traces.items():
        task = runs[0][0]
        uv = np.concatenate([task.frame.to_surface(a["tip_pos_m"])[:, :2] for _, a, _, _ in runs])
        fn = np.concatenate([a["normal_force_n"] for _, a, _, _ in runs])
        ok = sum(v["success"] for *_, v in runs)
        unit = "texts" if task.kind == "write" else "wipes"
        judged = "" if judged_texts is None else f" (judged: the first {judged_texts} of {task.repetitions} {unit})"
        title = f"{run}: condition {key}, {ok}/{len(runs)} succeed{judged}"
        ink_figure(out / f"ink-{key}.png", uv, fn, runs[0][2], title)
