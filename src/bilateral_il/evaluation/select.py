"""Closed-loop selection of a hierarchy's upper layer (issue 6; a departure from the paper, which picks checkpoints
by their validation loss).

The upper layer's seed moves closed-loop success as much as any recipe does (one recipe, upper seeds 0-4, the same
lower layer and trials: 19, 18, 3, 4 and 4 of 30), and its one-step validation loss does not tell which seed writes.
So: train K upper layers that differ only in their seed (initialisation, batch order, validation split), roll each
out with the run's lower layer on the perturbed simulator at the trained conditions, and keep the one that passes
the most trials (then the most letters; then the first seed). The rollouts draw their perturbations from their own
seed (SELECTION_SEED_OFFSET), not the evaluation's.

RUN/candidates/seed-S/   candidate S: its upper layer, a copy of the run's lower layer, its rollouts in select/
RUN/selection.json       each candidate's score and the seed kept; RUN/upper is a copy of that candidate's upper
A killed selection resumes: trained candidates and scored rollouts are kept.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from ..control import Gains
from ..io import write_json
from ..training.runs import copy_lower, train_run
from .evaluate import evaluate, run_task

SELECTION_SEED_OFFSET = 7_919
"""The rollouts of candidate selection use trial seed `seed + SELECTION_SEED_OFFSET`: other perturbations than
the evaluation's at `seed`."""


class SelectionError(ValueError):
    """A run whose upper layer cannot be selected as asked; the message says why."""


def _score(cand: Path, conditions: list[dict], trials: int, seed: int, gains: Gains, lower_checkpoint: int | None,
           progress: bool, judged_texts: int | None = None) -> dict:
    path = cand / "select" / "score.json"
    cached = json.loads(path.read_text()) if path.exists() else None
    if cached is not None and cached.get("judged_texts") == judged_texts:
        return cached
    t0 = time.perf_counter()
    info = evaluate(cand, conditions, trials, seed + SELECTION_SEED_OFFSET, cand / "select", gains, [lower_checkpoint],
                    progress=progress, judged_texts=judged_texts)
    rows = info["per_episode"]
    score = {"successes": sum(e["success"] for e in rows), "trials": len(rows),
             "letters_ok": sum(e["judge"].get("letters_ok", 0) for e in rows),
             "letters_total": sum(e["judge"].get("letters_total", 0) for e in rows),
             "rollout_seconds": time.perf_counter() - t0, "judged_texts": judged_texts}
    write_json(path, score)
    return score


def select_upper(run: Path, episodes, model: str, scheme: str, settings: dict, candidates: int, gains: Gains,
                 seed: int = 0, trials: int = 3, data_source: str = "", lower_checkpoint: int | None = None,
                 progress: bool = True, judged_texts: int | None = None) -> dict:
    """RUN must hold a trained lower layer. Trains upper layers at seeds seed … seed + candidates − 1 (with
    `settings`, as `train_run` reads them) into RUN/candidates, scores each by `trials` perturbed rollouts per
    trained condition with the lower layer at `lower_checkpoint` (None: its last epoch; the evaluation's choice)
    judged as the evaluation judges (`judged_texts`, see `evaluate`), copies the best into RUN/upper and returns
    what RUN/selection.json holds."""
    run = Path(run)
    log_path = run / "selection.json"
    if log_path.exists():
        return json.loads(log_path.read_text())
    if candidates < 1 or trials < 1:
        raise SelectionError(f"upper-layer selection needs at least 1 candidate and 1 trial, got {candidates} and {trials}")
    if not (run / "lower" / "metrics.json").exists():
        raise SelectionError(f"{run}: no trained lower layer (RUN/lower/metrics.json) to roll the candidates out with")
    scored = []
    for s in range(seed, seed + candidates):
        cand = run / "candidates" / f"seed-{s}"
        if not (cand / "lower").exists():
            copy_lower(run, cand, model, force=False)
        if not (cand / "upper" / "metrics.json").exists():
            train_run(cand, episodes, model, scheme, settings, s, data_source, progress=progress, layer="upper")
        conditions = run_task(cand)["trained_conditions"]
        train_s = json.loads((cand / "upper" / "metrics.json").read_text())["train_seconds"]
        scored.append({"seed": s, "train_seconds": train_s} | _score(cand, conditions, trials, seed, gains, lower_checkpoint,
                                                                            progress, judged_texts))
    best = max(scored, key=lambda c: (c["successes"], c["letters_ok"], -c["seed"]))
    tmp = run / "upper.selecting"
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(run / "candidates" / f"seed-{best['seed']}" / "upper", tmp)
    if (run / "upper").exists():
        shutil.rmtree(run / "upper")
    tmp.rename(run / "upper")
    log = {"kept_seed": best["seed"], "trials_per_condition": trials, "lower_checkpoint": lower_checkpoint,
           "candidates": scored,
           "seconds": sum(c["train_seconds"] + c["rollout_seconds"] for c in scored)}
    write_json(log_path, log)
    return log
