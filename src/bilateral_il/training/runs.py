"""Run folders: one trained layer per folder (config.json, normaliser.json, checkpoints/, last.pt, losses.csv,
metrics.json, loss.png); a hierarchy keeps its layers in RUN/upper and RUN/lower under one RUN/config.json."""

from __future__ import annotations

import csv
import io
import json
import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..data import Episode
from ..data.preprocess import MinMaxNormaliser, decimate, split_episodes
from ..io import atomic_path, write_json
from ..models import GOALS, UPPER, BilateralModel, ModelConfig
from ..models.schemes import make_scheme
from .data import (concatenated, contact_lowered, height_shifted, hold_baseline_loss, labelled_tensors, landing_lowered,
                   model_tensors, task_space, time_warped)
from .trainer import TrainConfig, evaluate, train

FLAT_CORES = ("lstm", "mtrnn", "cwrnn", "fsrnn")
FREE_RUNNING = 10**9  # an autoregressive number no sequence reaches: ground truth at t = 0 only
HIERARCHIES = ("prop1", "prop2")
DEFAULT_SIZES = {"lstm": {"hidden": 100, "layers": 1}, "mtrnn": {"fast": 100, "slow": 20, "tau_fast": 10.0,
                                                                   "tau_slow": 150.0, "io_to_io": False},
                 "cwrnn": {"hidden": 120, "modules": 4}, "fsrnn": {"hidden": 100, "slow_period": 20}}


class RunError(ValueError):
    """A run folder that cannot be used as asked; the message says why."""


def task_info(episodes: list[Episode]) -> dict:
    """What the demonstrations did, for evaluating the trained model on the same task later."""
    meta = episodes[0].meta
    conditions = sorted({json.dumps(e.meta.get("condition", {}), sort_keys=True) for e in episodes})
    return {"kind": meta.get("task_kind"), "text": meta.get("text"), "repetitions": meta.get("repetitions"),
            "duration_s": float(np.mean([e.duration_s for e in episodes])),
            "trained_conditions": [json.loads(c) for c in conditions], "task": episodes[0].task}


def split_sequences(episodes: list[Episode], val_fraction: float, seed: int):
    """Decimated sequences (all phases) of the training and validation episodes, split by episode."""
    train_ids, val_ids = split_episodes(len(episodes), val_fraction, np.random.default_rng(seed))
    seqs = lambda ids: [s for i in ids for s in decimate(episodes[i])]  # noqa: E731
    return seqs(train_ids), seqs(val_ids), train_ids, val_ids


@dataclass(frozen=True)
class LayerData:
    normaliser: MinMaxNormaliser
    train: dict
    val: dict
    hold: float
    """Validation loss of repeating the last state."""
    train_ids: list[int]
    val_ids: list[int]


def layer_data(episodes: list[Episode], model_cfg: ModelConfig, cfg: TrainConfig, grid: int = 1) -> LayerData:
    """Split by episode, fit the normaliser on the training episodes, and build both sets' tensors (in the tip's
    task space for a layer that works there: after the height shifts, which move joint-space sequences)."""
    train_seqs, val_seqs, train_ids, val_ids = split_sequences(episodes, cfg.val_fraction, cfg.seed)
    n = model_cfg.n_joints
    space = (lambda s: task_space(s, n)) if model_cfg.task_space else (lambda s: s)  # noqa: E731
    normaliser = MinMaxNormaliser.fit([space(s) for s in train_seqs], n, shared=model_cfg.residual,
                                      task_space=model_cfg.task_space)
    norm = lambda seqs: [normaliser.normalise(space(s)).astype(np.float32) for s in seqs]  # noqa: E731
    scheme = make_scheme(model_cfg.scheme, n)
    plane = np.random.default_rng([cfg.seed, 7]).uniform(  # 7: a stream of its own, apart from the goal dips'
        -cfg.height_shift_plane_mm, cfg.height_shift_plane_mm, (len(cfg.height_shifts_mm), len(train_seqs), 2))
    train_seqs = train_seqs + [height_shifted(s, h, n, cfg.height_shift_descent, plane_mm=tuple(plane[i, j]))
                               for i, h in enumerate(cfg.height_shifts_mm) for j, s in enumerate(train_seqs)]
    train_seqs = train_seqs + [time_warped(s, r) for r in cfg.time_warps for s in train_seqs]
    tensors = lambda seqs, sources=None: model_tensors(  # noqa: E731
        norm(seqs), scheme, n, grid, model_cfg.goal, cfg.grid_phases,
        None if sources is None else norm(sources))
    sources = None
    if cfg.goal_dip_mm > 0:  # one dip per sequence, uniform in [0, goal_dip_mm]
        rng = np.random.default_rng(cfg.seed)
        sources = [contact_lowered(s, rng.uniform(0, cfg.goal_dip_mm), n) for s in train_seqs]
    if cfg.goal_landing_dip_periods:  # one share per sequence, uniform in [0, 1]
        rng = np.random.default_rng([cfg.seed, 11])
        sources = [landing_lowered(s, model_cfg.goal.period, n, rng.uniform(),
                                   cfg.goal_landing_dip_periods) for s in train_seqs]
    return LayerData(normaliser, tensors(train_seqs, sources), tensors(val_seqs),
                     hold_baseline_loss(norm(val_seqs), scheme, grid), train_ids, val_ids)


def _checkpoint(model, optimiser, epoch: int, history: list[dict]) -> bytes:
    buf = io.BytesIO()
    torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict(), "epoch": epoch,
                "history": history}, buf)
    return buf.getvalue()


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _write_losses(path: Path, history: list[dict]) -> None:
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=["epoch", "train_loss", "val_loss", "wall_s", "share"])
    w.writeheader()
    w.writerows(history)
    with atomic_path(path) as tmp:
        tmp.write_text(out.getvalue())


def train_layer(layer_dir: Path, episodes: list[Episode], model_cfg: ModelConfig, cfg: TrainConfig,
                grid: int = 1, data_source: str = "", force: bool = False, progress: bool = True,
                stop_after_epoch: int | None = None, report=None, max_train_seconds: float | None = None,
                labelled: list[tuple[np.ndarray, np.ndarray]] = ()) -> dict:
    """Train (or resume) one layer in layer_dir; returns its metrics. With max_train_seconds the run ends, with a
    checkpoint, after the batch that spends that much training time (metrics say `budget_stopped`, which share of
    its last epoch's batches it trained, and `epochs_share` the epochs' shares summed), and stays ended on resume; a
    resume to more time goes on at the next epoch, the cut one stays cut.
    `labelled`: extra training sequences with given targets, in SI (see `labelled_tensors`; DAgger's)."""
    layer_dir = Path(layer_dir)
    config = {"model": model_cfg.to_dict(), "train": cfg.to_dict(), "grid": grid, "data": data_source,
              "n_joints": model_cfg.n_joints, "task": task_info(episodes)}
    if force and layer_dir.exists():
        shutil.rmtree(layer_dir)
    last = layer_dir / "last.pt"
    if (layer_dir / "config.json").exists():  # resume only the same run, possibly to more epochs
        old = json.loads((layer_dir / "config.json").read_text())
        same = lambda d: {k: v for k, v in d.items() if k not in ("train", "train_episodes", "val_episodes")}  # noqa: E731
        as_json = lambda d: json.loads(json.dumps(d))  # noqa: E731
        no_epochs = lambda d: {k: v for k, v in as_json(d).items() if k != "epochs"}  # noqa: E731
        if same(old) != same(as_json(config)):
            raise RunError(f"{layer_dir}: holds a run with another model or data; pass --force to replace it")
        # options added since that run was written take their defaults, so the run still resumes
        if no_epochs(TrainConfig().to_dict() | old["train"]) != no_epochs(cfg.to_dict()):
            raise RunError(f"{layer_dir}: holds a run with other training settings; pass --force to replace it")
    d = layer_data(episodes, model_cfg, cfg, grid)
    layer_dir.mkdir(parents=True, exist_ok=True)
    write_json(layer_dir / "config.json", config | {"train_episodes": d.train_ids, "val_episodes": d.val_ids})
    d.normaliser.save(layer_dir / "normaliser.json")
    torch.manual_seed(cfg.seed)
    model = BilateralModel(model_cfg)
    train_data, val_data, hold = d.train, d.val, d.hold
    if labelled:
        if model_cfg.task_space:
            raise RunError(f"{layer_dir}: labelled sequences (DAgger's) are joint-space states; this layer works in "
                           "the tip's task space")
        norm = d.normaliser.normalise
        train_data = concatenated(train_data, labelled_tensors([(norm(x), norm(f)) for x, f in labelled],
                                                               make_scheme(model_cfg.scheme, model_cfg.n_joints)))

    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start, history = 0, []
    if last.exists():
        state = torch.load(last, weights_only=False)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        start, history = state["epoch"], state["history"]

    def on_epoch(epoch, train_loss, val_loss, wall, opt, share):
        history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": "" if val_loss is None else val_loss,
                        "wall_s": wall, "share": share})
        if over_budget() and val_loss is None:  # the run ends here: validate and checkpoint this epoch
            model.eval()
            val_loss = history[-1]["val_loss"] = evaluate(model, val_data, cfg.ar)
        if epoch % cfg.checkpoint_every == 0 or epoch == cfg.epochs or over_budget():
            blob = _checkpoint(model, opt, epoch, history)
            _write_bytes(layer_dir / "checkpoints" / f"epoch-{epoch:06d}.pt", blob)
            _write_bytes(last, blob)
            _write_losses(layer_dir / "losses.csv", history)
            if report is not None:  # e.g. Optuna's pruning: may raise to end the run
                report(epoch, val_loss)
            if stop_after_epoch is not None and epoch >= stop_after_epoch:
                raise _Stop()
            if over_budget():
                raise _Budget()

    spent = lambda: sum(h["wall_s"] for h in history)  # noqa: E731
    over_budget = lambda: max_train_seconds is not None and spent() >= max_train_seconds  # noqa: E731
    if start < cfg.epochs and not over_budget():
        try:
            train(model, train_data, val_data, cfg, start, optimiser, on_epoch, progress,
                  budget_s=None if max_train_seconds is None else max_train_seconds - spent())
        except _Stop:
            return {"stopped_after_epoch": history[-1]["epoch"]}
        except _Budget:
            pass
    model.eval()
    last_share = history[-1].get("share", 1.0) if history else 1.0  # runs written before it: whole epochs
    metrics = {"val_loss": evaluate(model, val_data, cfg.ar), "val_loss_teacher_forced": evaluate(model, val_data, 1),
               "val_loss_free_running": evaluate(model, val_data, FREE_RUNNING),
               "hold_baseline_val_loss": hold, "train_seconds": float(spent()),
               "epochs": cfg.epochs, "epochs_trained": history[-1]["epoch"] if history else 0,
               "last_epoch_share": last_share, "epochs_share": float(sum(h.get("share", 1.0) for h in history)),
               "budget_stopped": bool(history) and (history[-1]["epoch"] < cfg.epochs or last_share < 1), "ar": cfg.ar,
               "train_sequences": len(d.train["inputs"]), "labelled_sequences": len(labelled),
               "val_sequences": len(d.val["inputs"])}
    write_json(layer_dir / "metrics.json", metrics)
    loss_figure(layer_dir / "loss.png", history, hold, str(layer_dir))
    return metrics


class _Stop(Exception):
    pass


class _Budget(Exception):
    pass


def loss_figure(path: Path, history: list[dict], hold: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ep = [h["epoch"] for h in history]
    ax.semilogy(ep, [h["train_loss"] for h in history], label="train")
    val = [(h["epoch"], h["val_loss"]) for h in history if h["val_loss"] != ""]
    if val:
        ax.semilogy(*zip(*val), "o-", label="validation")
    ax.axhline(hold, color="0.5", ls="--", label="hold last state (val)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def layer_configs(model: str, scheme: str, n_joints: int, sizes: dict, upper_sizes: dict, residual: bool = False,
                  upper_residual: bool = False, upper_task_space: bool = False):
    """(name, ModelConfig, grid) for each layer a --model trains: one for a flat core, upper and lower for a
    hierarchy. `residual` applies to every layer; `upper_residual` and `upper_task_space` to a hierarchy's upper
    layer alone (its goals reach the lower layer through each layer's own normaliser and space)."""
    core = model if model in FLAT_CORES else "lstm"
    wrong = sorted(set(sizes) - set(DEFAULT_SIZES[core]))
    if wrong:
        raise RunError(f"--{wrong[0].replace('_', '-')} does not apply to --model {model} (its sizes: "
                       f"{', '.join('--' + k.replace('_', '-') for k in DEFAULT_SIZES[core])})")
    if model in FLAT_CORES:
        return {"model": (ModelConfig(model, scheme, n_joints, DEFAULT_SIZES[model] | sizes, residual=residual), 1)}
    if model not in HIERARCHIES:
        raise RunError(f"unknown --model {model!r}: expected one of {', '.join(FLAT_CORES + HIERARCHIES)}")
    if scheme not in ("f2fl", "fl2fl"):
        raise RunError(f"a {model} lower layer is F2FL or FL2FL (paper §III-B/C), got --scheme {scheme}")
    if upper_task_space and (model != "prop1" or n_joints != 3):
        raise RunError(f"--upper-task-space needs a Proposed I run (prop1) of the 3-joint arm, whose goals are "
                       f"follower states; got --model {model} on {n_joints} joints")
    upper_scheme, grid = UPPER[model]
    upper = ModelConfig("lstm", upper_scheme, n_joints, DEFAULT_SIZES["lstm"] | upper_sizes,
                        residual=residual or upper_residual, task_space=upper_task_space)
    lower = ModelConfig("lstm", scheme, n_joints, DEFAULT_SIZES["lstm"] | sizes, GOALS[model], residual)
    return {"upper": (upper, grid), "lower": (lower, 1)}


SIZE_KEYS = tuple(dict.fromkeys(k for sizes in DEFAULT_SIZES.values() for k in sizes))  # every core's sizes


def train_run(run: Path, episodes: list[Episode], model: str, scheme: str, settings: dict, seed: int = 0,
              data_source: str = "", force: bool = False, progress: bool = True, layer: str | None = None,
              lower_from: Path | None = None, stop_after_epoch: int | None = None, member: int | None = None) -> dict:
    """Train what `bil train` trains into the run folder: one flat model, or a hierarchy's upper and lower layers (or
    one of them; the lower one possibly copied from another run; with `member` k and `layer` "upper" or "lower", only
    the k-th layer of that ensemble, and the caller writes the manifest once every member is trained). `settings` holds
    the training options and sizes by their flag names (ar, upper_ar, epochs, upper_epochs, lr, batch_size,
    upper_batch_size, chunk, lower_chunk, checkpoint_every, val_fraction, residual, upper_residual, upper_task_space,
    angle_weight, lower_angle_weight,
    upper_grid_phases, goal_noise, lower_goal_dip_mm, lower_goal_landing_dip_periods, lower_input_noise,
    upper_input_noise, upper_velocity_noise, upper_torque_noise, upper_time_warps, upper_height_shifts_mm,
    upper_height_shift_descent, upper_height_shift_plane_mm, lower_height_shifts_mm, upper_ensemble, lower_ensemble,
    max_train_seconds (per layer and member), hidden, …, upper_hidden); absent ones take their defaults. Returns each
    trained layer's metrics."""
    run = Path(run)
    pick = settings.get
    sizes = {k: settings[k] for k in SIZE_KEYS if settings.get(k) is not None}
    upper_sizes = {"hidden": settings["upper_hidden"]} if settings.get("upper_hidden") is not None else {}
    layers = layer_configs(model, scheme, episodes[0].n_joints, sizes, upper_sizes, bool(pick("residual", False)),
                           bool(pick("upper_residual", False)), bool(pick("upper_task_space", False)))
    members = {name: layer_names(settings, seed, name) for name in ("upper", "lower")}
    if member is not None and (layer not in members or not 0 <= member < len(members[layer])):
        raise RunError(f"member {member}: one of the layers 0 … {len(members.get(layer, [])) - 1} of an ensemble, "
                       f"with layer 'upper' or 'lower' (got layer {layer!r})")
    want = ["model"] if "model" in layers else ([layer] if layer else ["upper", "lower"])
    if lower_from is not None:
        members["lower"] = copy_lower(Path(lower_from), run, model, force)
        want = [w for w in want if w != "lower"]
    results = {}
    for name in want:
        model_cfg, grid = layers[name]
        ar = pick("ar") or 1
        epochs = pick("epochs") or 100
        per_layer = {  # options that apply to one layer of a hierarchy; the others keep their defaults
            "upper": {"epochs": pick("upper_epochs") or epochs, "ar": pick("upper_ar") or ar,
                      "batch_size": pick("upper_batch_size") or pick("batch_size") or 16,
                      "grid_phases": bool(pick("upper_grid_phases")), "input_noise": pick("upper_input_noise") or 0.0,
                      "velocity_input_noise": pick("upper_velocity_noise"),
                      "torque_input_noise": pick("upper_torque_noise"),
                      "time_warps": tuple(pick("upper_time_warps") or ()),
                      "height_shifts_mm": tuple(pick("upper_height_shifts_mm") or ()),
                      "height_shift_descent": bool(pick("upper_height_shift_descent")),
                      "height_shift_plane_mm": pick("upper_height_shift_plane_mm") or 0.0},
            "lower": {"goal_noise": pick("goal_noise") or 0.0, "input_noise": pick("lower_input_noise") or 0.0,
                      "goal_dip_mm": pick("lower_goal_dip_mm") or 0.0,
                      "goal_landing_dip_periods": pick("lower_goal_landing_dip_periods") or 0,
                      "height_shifts_mm": tuple(pick("lower_height_shifts_mm") or ()),
                      "angle_weight": pick("lower_angle_weight") or pick("angle_weight") or 1.0,
                      "chunk": pick("lower_chunk") or pick("chunk")}}.get(name, {})
        cfg = TrainConfig(**({"epochs": epochs, "ar": ar, "batch_size": pick("batch_size") or 16,
                              "angle_weight": pick("angle_weight") or 1.0, "chunk": pick("chunk")} | per_layer),
                          lr=pick("lr") or 3e-3, checkpoint_every=pick("checkpoint_every") or 10,
                          seed=seed, val_fraction=pick("val_fraction") or 0.2)
        # an ensemble: its members differ only in their seed
        for k, folder in enumerate(members.get(name, [name])):
            if member is not None and k != member:  # member implies layer "upper" or "lower" (checked above)
                continue
            layer_dir = run if name == "model" else run / folder
            results[folder] = train_layer(layer_dir, episodes, model_cfg, replace(cfg, seed=seed + k), grid,
                                          data_source, force and lower_from is None, progress, stop_after_epoch,
                                          max_train_seconds=pick("max_train_seconds"))
    if "model" not in layers and member is None:
        write_hierarchy_manifest(run, model, scheme, None if lower_from is None else str(lower_from),
                                 members["upper"] if "upper" in want else None,
                                 members["lower"] if "lower" in want or lower_from is not None else None)
    return results


def layer_names(settings: dict, seed: int, name: str) -> list[str]:
    """A hierarchy's upper or lower layer folders: "upper" or "lower", and with `upper_ensemble` or
    `lower_ensemble` K > 1 (departures from the paper) K − 1 more trained alike at seeds seed + 1 … seed + K − 1,
    "<name>-seed<S>"; the policy averages their goals or commands."""
    return [name] + [f"{name}-seed{seed + k}" for k in range(1, settings.get(f"{name}_ensemble") or 1)]


def layer_dirs(manifest: dict, name: str) -> list[str]:
    """A hierarchy's upper or lower layer folders, relative to the run (RUN/config.json's layers.<name>): one, or
    an ensemble whose outputs the policy averages (`upper_ensemble`, `lower_ensemble`; departures from the
    paper)."""
    folders = manifest.get("layers", {}).get(name, name)
    return [folders] if isinstance(folders, str) else list(folders)


def write_hierarchy_manifest(run: Path, model: str, scheme: str, lower_from: str | None = None,
                             uppers: list[str] | None = None, lowers: list[str] | None = None) -> None:
    """`uppers`, `lowers`: the upper and lower layer folders (None: those the manifest names already, or "upper"
    and "lower")."""
    manifest_path = run / "config.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    named = lambda name, folders: manifest.get("layers", {}).get(name, name) if folders is None else \
        folders[0] if len(folders) == 1 else folders  # noqa: E731
    manifest.update({"kind": "hierarchy", "model": model, "scheme": scheme,
                     "layers": {"upper": named("upper", uppers), "lower": named("lower", lowers)},
                     "written": time.strftime("%Y-%m-%dT%H:%M:%S")})
    if lower_from:
        manifest["lower_from"] = lower_from
    write_json(manifest_path, manifest)


def copy_lower(src_run: Path, dst_run: Path, model: str, force: bool) -> list[str]:
    """Reuse a trained lower layer (paper experiment 3): copy SRC/lower (and the other members of an ensemble)
    into DST; returns the folders' names."""
    src = Path(src_run) / "lower"
    if not (src / "metrics.json").exists():
        raise RunError(f"--lower-from {src_run}: no trained lower layer in {src}")
    manifest = json.loads((Path(src_run) / "config.json").read_text())
    if manifest.get("model") != model:
        raise RunError(f"--lower-from {src_run}: its lower layer belongs to {manifest.get('model')}, not {model}")
    folders = layer_dirs(manifest, "lower")
    for folder in folders:
        dst = Path(dst_run) / folder
        if dst.exists():
            if not force:
                raise RunError(f"{dst} exists; pass --force to replace it")
            shutil.rmtree(dst)
        shutil.copytree(Path(src_run) / folder, dst)
    return folders
