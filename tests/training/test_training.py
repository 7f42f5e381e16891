"""The autoregressive number, goal refresh, chunked BPTT and resume."""

import json

import numpy as np
import pytest
import torch

from bilateral_il.data import Episode
from bilateral_il.models import GOALS, BilateralModel, ModelConfig, make_scheme
from bilateral_il.training import TrainConfig, train_layer
from bilateral_il.training.data import goal_sequence, model_tensors
from bilateral_il.training.trainer import run_sequences


class Probe(torch.nn.Module):
    """A core that records its inputs and predicts 100 + t in every channel."""

    def __init__(self, d_in, d_out):
        super().__init__()
        self.d_out, self.seen = d_out, []
        self.w = torch.nn.Parameter(torch.zeros(1))

    def init_state(self, batch):
        return (torch.zeros(batch, 1),)

    def step(self, x, state, t):
        self.seen.append((t, x.clone()))
        return torch.full((x.shape[0], self.d_out), 100.0 + t) + self.w, state


@pytest.mark.parametrize("N", [1, 5, 20])
def test_autoregressive_feeding_rule(N):
    """Ground truth when t mod N == 0, else the previous step's prediction, for the fed-back (F) channels only."""
    model = BilateralModel(ModelConfig("lstm", "f2fl", 1))
    model.core = Probe(3, 6)
    T = 41
    inputs = torch.arange(T, dtype=torch.float32)[None, :, None].repeat(1, 1, 3)  # ground truth = t
    model.unroll(inputs, model.init_state(1), 0, N)
    for t, x in model.core.seen:
        expected = float(t) if t % N == 0 else 100.0 + (t - 1)
        assert torch.all(x == expected), (N, t, x)


def test_t_is_carried_across_chunks():
    """Chunked and whole-sequence passes give the same loss: the state, the last prediction and t carry on."""
    torch.manual_seed(0)
    model = BilateralModel(ModelConfig("cwrnn", "f2fl", 1, {"hidden": 8, "modules": 4}))
    seqs = [np.random.default_rng(i).normal(size=(37, 6)).astype(np.float32) for i in range(3)]
    data = model_tensors(seqs, model.scheme, 1)
    with torch.no_grad():
        whole = run_sequences(model, data, 5, None)
        chunked = run_sequences(model, data, 5, 7)
    assert chunked == pytest.approx(whole, rel=1e-6)


def test_goal_refresh_periods():
    T = 100
    s = np.arange(T, dtype=float)[:, None].repeat(6, axis=1)  # channel values = t
    g1 = goal_sequence(s, GOALS["prop1"], 1)  # F(t_r + 20), t_r = 20⌊t/20⌋
    assert g1.shape == (T, 3)
    assert g1[0, 0] == 20 and g1[19, 0] == 20 and g1[20, 0] == 40 and g1[99, 0] == 99  # clamped at the end
    g2 = goal_sequence(s, GOALS["prop2"], 1)  # θ_f(t_r + 10 … 40), t_r = 10⌊t/10⌋
    assert g2.shape == (T, 4) and g2[13].tolist() == [20, 30, 40, 50] and g2[9].tolist() == [10, 20, 30, 40]


def _episodes(n=4, T=400):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        t = np.arange(T) / 1000
        f = np.stack([np.sin(2 * np.pi * (0.5 + 0.1 * i) * t + k) for k in range(3)], axis=1)
        out.append(Episode(1000.0, f + 0.01 * rng.normal(size=f.shape), f * 1.1, "wave"))
    return out


def test_resume_after_a_stop_gives_the_same_weights(tmp_path):
    eps = _episodes()
    cfg = TrainConfig(epochs=6, ar=2, checkpoint_every=2, batch_size=8, chunk=5)
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    train_layer(tmp_path / "a", eps, mc, cfg, progress=False)
    stopped = train_layer(tmp_path / "b", eps, mc, cfg, progress=False, stop_after_epoch=2)
    assert stopped == {"stopped_after_epoch": 2}
    assert not (tmp_path / "b/metrics.json").exists()
    train_layer(tmp_path / "b", eps, mc, cfg, progress=False)
    a = torch.load(tmp_path / "a/last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b/last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(p.name for p in (tmp_path / "b/checkpoints").iterdir()) == \
        ["epoch-000002.pt", "epoch-000004.pt", "epoch-000006.pt"]  # all kept
    metrics = json.loads((tmp_path / "b/metrics.json").read_text())
    assert {"val_loss", "hold_baseline_val_loss", "train_seconds"} <= set(metrics)
    assert (tmp_path / "b/loss.png").exists() and (tmp_path / "b/losses.csv").read_text().count("\n") == 7


def test_an_epoch_checkpoint_is_the_run_of_that_many_epochs(tmp_path):
    """Adam at a constant rate and per-epoch draws: a longer run's epoch-E checkpoint holds the weights an E-epoch
    run trains (what lets `bil eval --upper-checkpoint` stand in for a recipe of fewer upper epochs)."""
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    settings = dict(ar=1, checkpoint_every=2, batch_size=8, chunk=5, input_noise=0.2)
    train_layer(tmp_path / "long", eps, mc, TrainConfig(epochs=6, **settings), progress=False)
    train_layer(tmp_path / "short", eps, mc, TrainConfig(epochs=4, **settings), progress=False)
    a = torch.load(tmp_path / "long/checkpoints/epoch-000004.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "short/last.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    c = torch.load(tmp_path / "long/last.pt", weights_only=False)["model"]
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_a_run_with_other_settings_is_not_resumed(tmp_path):
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=1, ar=1), progress=False)
    with pytest.raises(ValueError, match="other training settings"):
        train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=1, ar=5), progress=False)


def test_a_run_written_before_an_option_existed_resumes(tmp_path):
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=1), progress=False)
    path = tmp_path / "r" / "config.json"
    config = json.loads(path.read_text())
    del config["train"]["input_noise"]  # as an older version wrote it
    path.write_text(json.dumps(config))
    assert train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=2), progress=False)["epochs_trained"] == 2


def test_a_time_budget_ends_the_run_after_the_batch_past_it_with_a_checkpoint(tmp_path):
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    cfg = TrainConfig(epochs=20, checkpoint_every=10)
    m = train_layer(tmp_path / "r", eps, mc, cfg, progress=False, max_train_seconds=1e-9)
    n_batches = -(-m["train_sequences"] // cfg.batch_size)
    assert n_batches >= 3
    # one batch of epoch 1, not the rest of it, nor epoch 10 (the next checkpoint)
    assert m["budget_stopped"] and m["epochs_trained"] == 1 and m["last_epoch_share"] == 1 / n_batches
    assert [p.name for p in (tmp_path / "r/checkpoints").iterdir()] == ["epoch-000001.pt"]
    history = torch.load(tmp_path / "r/last.pt", weights_only=False)["history"]
    assert history[-1]["val_loss"] != ""  # selectable as a checkpoint
    assert train_layer(tmp_path / "r", eps, mc, cfg, progress=False, max_train_seconds=1e-9)["epochs_trained"] == 1


def test_a_resumed_run_counts_the_time_it_already_spent(tmp_path):
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    first = train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=1), progress=False)
    n_batches = -(-first["train_sequences"] // TrainConfig().batch_size)
    state = torch.load(tmp_path / "r/last.pt", weights_only=False)
    del state["history"][0]["share"]  # as written before the share was kept
    torch.save(state, tmp_path / "r/last.pt")
    m = train_layer(tmp_path / "r", eps, mc, TrainConfig(epochs=3), progress=False,
                    max_train_seconds=state["history"][0]["wall_s"] + 1e-9)
    assert m["epochs_trained"] == 2 and m["last_epoch_share"] == 1 / n_batches and m["budget_stopped"]
    assert m["epochs_share"] == 1 + 1 / n_batches
    assert (tmp_path / "r/losses.csv").read_text().splitlines()[1].endswith(",")  # epoch 1: no share written


def test_a_budget_that_cuts_the_only_epoch_is_reported_as_stopped(tmp_path):
    eps = _episodes()
    mc = ModelConfig("lstm", "f2fl", 1, {"hidden": 8})
    cut = train_layer(tmp_path / "cut", eps, mc, TrainConfig(epochs=1), progress=False, max_train_seconds=1e-9)
    whole = train_layer(tmp_path / "whole", eps, mc, TrainConfig(epochs=1), progress=False, max_train_seconds=1e9)
    assert cut["budget_stopped"] and cut["epochs_trained"] == 1 and cut["last_epoch_share"] < 1
    assert not whole["budget_stopped"] and whole["last_epoch_share"] == 1
    assert (tmp_path / "cut/losses.csv").read_text().splitlines()[0] == "epoch,train_loss,val_loss,wall_s,share"


def test_training_beats_holding_the_last_state(tmp_path):
    """A small LSTM F2FL learns the waves below the hold-last-state baseline."""
    m = train_layer(tmp_path / "r", _episodes(6, 1000), ModelConfig("lstm", "f2fl", 1, {"hidden": 32}),
                    TrainConfig(epochs=40, ar=1, checkpoint_every=40, batch_size=8, chunk=25), progress=False)
    assert m["val_loss"] < m["hold_baseline_val_loss"], m


def test_grid_phases_keep_every_phase_of_a_coarse_grid():
    s = np.arange(40, dtype=np.float32)[:, None].repeat(6, axis=1)  # channel values = t
    scheme = make_scheme("upper1", 1)
    one = model_tensors([s], scheme, 1, grid=4)
    every = model_tensors([s], scheme, 1, grid=4, grid_phases=True)
    assert one["inputs"].shape == (1, 10, 3) and every["inputs"].shape == (4, 10, 3)
    assert every["inputs"][:, 0, 0].tolist() == [0, 1, 2, 3] and every["inputs"][2, :3, 0].tolist() == [2, 6, 10]
    assert every["targets"][2, 0, 0] == 6  # F at the next step of its own grid


def test_goal_noise_is_constant_over_each_refresh_period():
    from bilateral_il.training.trainer import noisy_goals

    goals = torch.zeros(2, 45, 3)
    noisy = noisy_goals(goals, 20, 0.1, np.random.default_rng(0))
    assert noisy.shape == goals.shape
    assert torch.all(noisy[:, :20] == noisy[:, :1]) and torch.all(noisy[:, 40:] == noisy[:, 40:41])
    assert not torch.allclose(noisy[:, 0], noisy[:, 20]) and 0.03 < float(noisy.std()) < 0.3


def test_time_warp_replays_a_sequence_faster_or_slower():
    from bilateral_il.training.data import time_warped

    t = np.arange(11, dtype=float)
    s = np.stack([t, np.ones(11), t * 0 + 3, 2 * t, np.ones(11), t * 0 - 1], axis=1)  # θ = t, ω = 1, τ = 3 (F and L)
    fast = time_warped(s, 2.0)
    assert fast[:, 0].tolist() == [0, 2, 4, 6, 8, 10] and np.all(fast[:, 1] == 2) and np.all(fast[:, 2] == 3)
    slow = time_warped(s, 0.5)
    assert len(slow) == 21 and slow[3, 3] == 3.0 and np.all(slow[:, 4] == 0.5) and np.all(slow[:, 5] == -1)


def test_input_noise_per_slot_sets_velocities_apart():
    from bilateral_il.training.trainer import input_noise_std

    model = BilateralModel(ModelConfig("lstm", "upper1", 2))  # inputs θ ω τ θ ω τ
    assert input_noise_std(model, TrainConfig()) is None
    assert input_noise_std(model, TrainConfig(input_noise=0.1)).tolist() == pytest.approx([0.1] * 6)
    std = input_noise_std(model, TrainConfig(input_noise=0.1, velocity_input_noise=0.5))
    assert std.tolist() == pytest.approx([0.1, 0.5, 0.1] * 2)
    std = input_noise_std(model, TrainConfig(input_noise=0.2, torque_input_noise=0.0))
    assert std.tolist() == pytest.approx([0.2, 0.2, 0.0] * 2)  # angles, velocities noisy; contact torques clean


def test_height_shift_lifts_both_tips_and_keeps_velocities_and_torques():
    from bilateral_il.sim.kinematics import forward, inverse
    from bilateral_il.training.data import height_shifted

    path = np.stack([np.linspace(0.17, 0.20, 30), np.linspace(-0.02, 0.03, 30), np.full(30, 0.045)], axis=1)
    q = inverse(path)  # (30, 3) at once: the vectorised kinematics
    assert np.allclose(forward(q), path, atol=1e-12)
    s = np.zeros((30, 18))
    s[:, 0:9:3], s[:, 9:18:3] = q, inverse(path - [0, 0, 0.002])  # the leader pressed 2 mm lower
    s[:, 1::3], s[:, 2::3] = 0.3, -0.1  # velocities, torques
    up = height_shifted(s, 12.0, 3)
    for arm in (slice(0, 9, 3), slice(9, 18, 3)):
        assert np.allclose(forward(up[:, arm]) - forward(s[:, arm]), [0, 0, 0.012], atol=1e-12)
    assert np.array_equal(up[:, 1::3], s[:, 1::3]) and np.array_equal(up[:, 2::3], s[:, 2::3])
    assert np.allclose(height_shifted(up, -12.0, 3), s, atol=1e-12)
    aside = height_shifted(s, 12.0, 3, plane_mm=(5.0, -3.0))  # written elsewhere on the paper too
    for arm in (slice(0, 9, 3), slice(9, 18, 3)):
        assert np.allclose(forward(aside[:, arm]) - forward(s[:, arm]), [0.005, -0.003, 0.012], atol=1e-12)
    assert np.array_equal(aside[:, 1::3], s[:, 1::3]) and np.array_equal(aside[:, 2::3], s[:, 2::3])
    with pytest.raises(ValueError, match="height shift \\+500 mm"):
        height_shifted(s, 500.0, 3)


def test_plane_shifts_move_each_shifted_copy_apart_and_leave_the_originals():
    from dataclasses import replace

    from bilateral_il.sim.kinematics import forward, inverse
    from bilateral_il.training.runs import layer_data

    T = 400  # 0.4 s at 1 kHz along x on a 45 mm paper; decimated: 20 sequences of 20 steps each
    path = np.stack([np.linspace(0.17, 0.20, T), np.zeros(T), np.full(T, 0.045)], axis=1)
    state = np.zeros((T, 9))
    state[:, 0::3] = inverse(path)
    episodes = [Episode(1000.0, state + 1e-4 * k, state, "write") for k in range(3)]
    cfg = ModelConfig("lstm", "f2fl", 3, {"hidden": 4, "layers": 1})
    base = TrainConfig(epochs=1, val_fraction=0.34, height_shifts_mm=(-6.0, 6.0))
    plain, moved = (layer_data(episodes, cfg, replace(base, height_shift_plane_mm=p)) for p in (0.0, 10.0))
    n = len(plain.train["inputs"]) // 3  # the originals, then each shift's copies
    assert torch.equal(plain.train["inputs"][:n], moved.train["inputs"][:n])

    def first_tips(d):  # mm, each sequence's first step
        full = np.zeros((len(d.train["inputs"]), 18))
        full[:, :9] = d.train["inputs"][:, 0].numpy()
        return 1000 * forward(d.normaliser.denormalise(full)[:, 0:9:3])

    offsets = (first_tips(moved) - first_tips(plain))[n:]
    assert np.allclose(offsets[:, 2], 0, atol=1e-3) and np.abs(offsets[:, :2]).max() <= 10.0 + 1e-3
    assert offsets[:, :2].std(axis=0).min() > 4.0  # one draw per copy: uniform within ±10 mm has a std of 5.8
    with pytest.raises(ValueError, match="needs height"):
        TrainConfig(height_shift_plane_mm=10.0)


def test_a_descent_height_shift_keeps_the_hover_start_and_the_descent_speed():
    from bilateral_il.sim.kinematics import forward, inverse
    from bilateral_il.training.data import height_shifted

    # 50 steps of descent from 90 to 45 mm (0.9 mm a step), then 30 steps of writing along x on the paper; the
    # contact is found at step 49, the first within 1 mm of the paper (45.9 mm): 44.1 mm deep
    z = np.concatenate([np.linspace(0.090, 0.045, 51)[:-1], np.full(30, 0.045)])
    x = np.concatenate([np.full(50, 0.17), np.linspace(0.17, 0.20, 30)])
    path = np.stack([x, np.zeros(80), z], axis=1)
    s = np.zeros((80, 18))
    s[:, 0:9:3] = s[:, 9:18:3] = inverse(path)
    s[:, 1:9:3] = s[:, 10:18:3] = np.gradient(s[:, 0:9:3], 0.02, axis=0)  # the velocities the angles imply
    s[50:, 2::3] = -0.1  # contact torques
    down = height_shifted(s, -10.0, 3, descent=True)
    steps = round(49 * 54.1 / 44.1)  # the approach stretched to 54.1 mm at the same speed: 60 steps
    assert len(down) == steps + 80 - 49
    tip = forward(down[:, 0:9:3])
    assert np.allclose(tip[0], path[0], atol=1e-9)  # the hover start kept
    assert np.allclose(np.diff(tip[:steps, 2]), -0.0541 / steps, atol=2e-5)  # one speed all the way down
    assert np.allclose(tip[steps:], path[49:] - [0, 0, 0.010], atol=1e-9)  # then the writing, 10 mm lower
    assert np.array_equal(down[61:, 2::3], s[50:, 2::3])  # torques as recorded
    implied = np.gradient(down[:, 0:9:3], 0.02, axis=0)  # velocities: stretched, plus the shift's own rate
    smooth = np.r_[2:57, 63:88]  # away from the ends and the corner at contact, where differences smear
    assert np.abs(down[smooth, 1:9:3] - implied[smooth]).max() < 0.01 * np.abs(implied).max()
    up = height_shifted(s, 12.0, 3, descent=True)  # upwards: a shorter approach, the same speed
    assert len(up) == round(49 * 32.1 / 44.1) + 80 - 49
    assert np.allclose(forward(up[-30:, 0:9:3]), path[-30:] + [0, 0, 0.012], atol=1e-9)
    with pytest.raises(ValueError, match="descends 0.0 mm"):
        height_shifted(np.tile(s[50], (10, 1)), -10.0, 3, descent=True)
    with pytest.raises(ValueError, match="to leave 2 mm"):
        height_shifted(s, 43.0, 3, descent=True)


def test_landing_lowered_moves_only_the_goal_of_the_first_landing_by_a_share_of_a_period_of_descent():
    from bilateral_il.sim.kinematics import forward, inverse
    from bilateral_il.training.data import landing_lowered

    # descent from 90 mm at 0.5 mm a step (25 mm/s) to the paper at 70 mm, reached at step 40; on the paper to
    # step 70, a lift to 78 mm and a second landing at step 90, on the paper to the end
    z = np.concatenate([0.090 - 0.0005 * np.arange(40), np.full(30, 0.070), np.linspace(0.070, 0.078, 10),
                        np.linspace(0.078, 0.070, 10), np.full(30, 0.070)])
    path = np.stack([np.linspace(0.17, 0.20, len(z)), np.zeros(len(z)), z], axis=1)
    s = np.zeros((len(z), 18))
    s[:, 0:9:3] = s[:, 9:18:3] = inverse(path)
    s[:, 1::3], s[:, 2::3] = 0.3, -0.1
    low = landing_lowered(s, 20, 3, 0.5)
    # the period of the first landing starts at step 20 (in the air, 80 mm) and ends at 40 (touching): the goal
    # read there, step 40's pose, goes half of 20 steps x 0.5 mm under the paper; nothing else moves
    tip = forward(low[:, 0:9:3])
    assert np.isclose(tip[40, 2], 0.070 - 0.5 * 20 * 0.0005, atol=1e-9)
    assert np.allclose(tip[40, :2], path[40, :2], atol=1e-9)
    changed = np.nonzero(np.any(low != s, axis=1))[0]
    assert changed.tolist() == [40]
    assert np.array_equal(low[:, 9:], s[:, 9:]) and np.array_equal(low[:, 1:9:3], s[:, 1:9:3])
    assert np.allclose(landing_lowered(s, 20, 3, 0.0), s, atol=1e-12)
    assert np.array_equal(landing_lowered(s[50:], 20, 3, 1.0), s[50:])  # starts on the paper: no first landing
    # over three periods: the goals read at steps 40, 60 and 80 go 3/3, 2/3 and 1/3 of the dip down
    low3 = landing_lowered(s, 20, 3, 0.5, periods=3)
    assert np.nonzero(np.any(low3 != s, axis=1))[0].tolist() == [40, 60, 80]
    assert np.allclose(forward(low3[[40, 60, 80], 0:9:3])[:, 2] - z[[40, 60, 80]], -0.005 * np.array([3, 2, 1]) / 3,
                       atol=1e-9)


def test_contact_lowered_goals_go_under_the_paper_only_where_the_pen_touches():
    from bilateral_il.sim.kinematics import forward, inverse
    from bilateral_il.training.data import contact_lowered

    # 20 steps of descent from 90 to 45.5 mm, then 20 on the paper at 45 mm: the last step of the descent is
    # within 1 mm of the paper, so it counts as touching
    z = np.concatenate([np.linspace(0.090, 0.0455, 20), np.full(20, 0.045)])
    path = np.stack([np.linspace(0.17, 0.20, 40), np.zeros(40), z], axis=1)
    s = np.zeros((40, 18))
    s[:, 0:9:3] = s[:, 9:18:3] = inverse(path)
    s[:, 1::3], s[:, 2::3] = 0.3, -0.1
    low = contact_lowered(s, 6.0, 3)
    dz = forward(low[:, 0:9:3])[:, 2] - z
    assert np.allclose(dz[19:], -0.006, atol=1e-12) and np.array_equal(low[:19], s[:19])
    assert np.allclose(forward(low[:, 0:9:3])[:, :2], path[:, :2], atol=1e-12)  # straight down
    assert np.array_equal(low[:, 9:], s[:, 9:]) and np.array_equal(low[:, 1:9:3], s[:, 1:9:3])  # leader, ω kept
    # as goal sources: the inputs and targets stay the sequence's, the goals are read from the lowered copy
    scheme, goal = make_scheme("f2fl", 3), GOALS["prop1"]
    plain = model_tensors([s.astype(np.float32)], scheme, 3, goal=goal)
    dipped = model_tensors([s.astype(np.float32)], scheme, 3, goal=goal, goal_sources=[low.astype(np.float32)])
    assert torch.equal(plain["inputs"], dipped["inputs"]) and torch.equal(plain["targets"], dipped["targets"])
    assert torch.allclose(dipped["goals"][0], torch.as_tensor(goal_sequence(low, goal, 3), dtype=torch.float32))
    assert not torch.equal(plain["goals"], dipped["goals"])
