"""The recurrent cores against spec-models §1-§3, with hand-computed cases."""

import pytest
import torch

from bilateral_il.models import BilateralModel, ModelConfig, make_scheme
from bilateral_il.models.cwrnn import CWRNNCore, active_units, block_mask
from bilateral_il.models.fsrnn import FSRNNCore
from bilateral_il.models.lstm import LSTMCore
from bilateral_il.models.mtrnn import MTRNNCore


def test_cwrnn_mask_lets_slow_modules_feed_fast_ones():
    m = block_mask(3, 2)  # rows receive, columns send; modules sorted fast → slow
    assert m[0].tolist() == [1, 1, 1, 1, 1, 1]  # the fastest module hears everyone
    assert m[5].tolist() == [0, 0, 0, 0, 1, 1]  # the slowest hears only itself
    assert m[2].tolist() == [0, 0, 1, 1, 1, 1]
    assert [active_units(t, 3, 2) for t in range(5)] == [6, 2, 4, 2, 6]


def test_cwrnn_inactive_modules_copy_their_state():
    torch.manual_seed(0)
    core = CWRNNCore(3, 2, hidden=6, modules=3)
    (h,) = core.init_state(1)
    x = torch.randn(1, 3)
    _, (h0,) = core.step(x, (h,), 0)
    _, (h1,) = core.step(x, (h0,), 1)  # only module 0 (units 0-1) updates at t = 1
    assert torch.equal(h1[:, 2:], h0[:, 2:]) and not torch.equal(h1[:, :2], h0[:, :2])
    _, (h2,) = core.step(x, (h1,), 2)  # modules 0 and 1 at t = 2
    assert torch.equal(h2[:, 4:], h1[:, 4:]) and not torch.equal(h2[:, 2:4], h1[:, 2:4])


def test_mtrnn_leak_acts_on_u():
    core = MTRNNCore(2, 2, fast=3, slow=2, tau_io=2.0, tau_fast=4.0, tau_slow=10.0)
    with torch.no_grad():
        core.W.zero_()
        core.b.fill_(1.0)
    (u,) = core.init_state(1)
    _, (u1,) = core.step(torch.zeros(1, 2), (u,), 0)
    # u_1 = (1 − 1/τ)·0 + (1/τ)·b
    assert torch.allclose(u1, 1.0 / core.tau)
    _, (u2,) = core.step(torch.zeros(1, 2), (u1,), 1)
    assert torch.allclose(u2, (1 - 1 / core.tau) * u1 + 1 / core.tau)


def test_mtrnn_connection_table():
    core = MTRNNCore(2, 2, fast=3, slow=2)
    io, cf, cs = slice(0, 2), slice(2, 5), slice(5, 7)
    M = core.mask
    assert M[io, cf].all() and not M[io, io].any() and not M[io, cs].any()  # I/O ← Fast
    assert M[cf, io].all() and M[cf, cf].all() and M[cf, cs].all()  # Fast ← I/O, Fast, Slow
    assert M[cs, cf].all() and M[cs, cs].all() and not M[cs, io].any()  # Slow ← Fast, Slow
    assert MTRNNCore(2, 2, 3, 2, io_to_io=True).mask[io, io].all()
    (u,) = core.init_state(1)
    y, _ = core.step(torch.randn(1, 2), (u,), 0)
    y.sum().backward()
    assert (core.W.grad * (1 - M)).abs().sum() == 0  # masked weights get no gradient
    with pytest.raises(ValueError, match="equal input and output"):
        MTRNNCore(9, 18)


def test_fsrnn_slow_cell_holds_for_twenty_steps():
    torch.manual_seed(0)
    core = FSRNNCore(3, 2, hidden=4, slow_period=20)
    state = core.init_state(1)
    x = torch.randn(1, 3)
    slow = []
    for t in range(41):
        _, state = core.step(x, state, t)
        slow.append(state[2].clone())
    assert not torch.equal(slow[0], core.init_state(1)[2])  # t = 0 updates
    assert all(torch.equal(slow[t], slow[0]) for t in range(1, 20))
    assert not torch.equal(slow[20], slow[19]) and all(torch.equal(slow[t], slow[20]) for t in range(21, 40))
    assert not torch.equal(slow[40], slow[39])


def test_fsrnn_wiring():
    core = FSRNNCore(3, 2, hidden=4)
    assert core.f1.input_size == 3 and core.s.input_size == 4 and core.f2.input_size == 4
    assert core.fc1.in_features == 4 and core.fc2.out_features == 2  # two FC layers on the slow path


def test_lstm_step_equals_fused_sequence():
    torch.manual_seed(0)
    core = LSTMCore(9, 18, hidden=20, layers=2)
    x = torch.randn(3, 8, 9)
    y_seq, _ = core.sequence(x, core.init_state(3), 0)
    state, ys = core.init_state(3), []
    for t in range(8):
        y, state = core.step(x[:, t], state, t)
        ys.append(y)
    assert torch.allclose(torch.stack(ys, 1), y_seq, atol=1e-6)


def test_schemes_and_sizes_from_the_data():
    f2fl = make_scheme("f2fl", 1)
    assert f2fl.d_in == 3 and f2fl.d_out == 6 and f2fl.feedback == ((0, 0), (1, 1), (2, 2))
    assert make_scheme("fl2fl", 3).d_in == 18 and make_scheme("f2l", 3).feedback == ()
    up2 = make_scheme("upper2", 3)
    assert up2.inputs == (0, 3, 6) and up2.d_out == 12 and up2.max_horizon == 4
    with pytest.raises(ValueError, match="MTRNN needs equal"):
        ModelConfig("mtrnn", "f2fl", 3)
    BilateralModel(ModelConfig("mtrnn", "fl2fl", 1, {"fast": 4, "slow": 2}))
