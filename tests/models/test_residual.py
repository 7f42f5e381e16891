"""The residual option (each target starts from ± the follower's present value of its channel), the upper-layer options."""

import numpy as np
import pytest
import torch

from bilateral_il.data.preprocess import MinMaxNormaliser
from bilateral_il.models import BilateralModel, ModelConfig
from bilateral_il.models.schemes import make_scheme


def test_follower_base_maps_each_target_to_the_followers_channel():
    slots, signs = make_scheme("f2fl", 1).follower_base()  # targets F θ ω τ, L θ ω τ; inputs F θ ω τ
    assert slots == [0, 1, 2, 0, 1, 2]
    assert signs == [1, 1, 1, 1, 1, -1]  # the leader's torque is minus the follower's under 4ch control
    slots, signs = make_scheme("fl2fl", 2).follower_base()  # inputs F(6) then L(6): the base is always F
    assert slots == list(range(6)) * 2 and signs == [1] * 6 + [1, 1, -1, 1, 1, -1]
    slots, _ = make_scheme("upper2", 3).follower_base()  # θ at +10 … +40 from the present θ
    assert slots == [0, 1, 2] * 4


def test_residual_model_with_a_silent_core_holds_the_follower_state():
    torch.manual_seed(0)
    model = BilateralModel(ModelConfig("lstm", "f2fl", 1, {"hidden": 8}, residual=True))
    torch.nn.init.zeros_(model.core.out.weight)
    torch.nn.init.zeros_(model.core.out.bias)
    x = torch.randn(2, 5, 3)
    y1, _, _ = model.unroll(x, model.init_state(2), 0, 1)  # teacher forcing, the fused path
    assert torch.allclose(y1, torch.cat([x, x[..., :2], -x[..., 2:]], dim=2))
    y5, _, _ = model.unroll(x, model.init_state(2), 0, 5)  # step by step, F̂ fed back
    assert torch.allclose(y5[:, 0], torch.cat([x[:, 0], x[:, 0, :2], -x[:, 0, 2:]], dim=1))
    assert torch.allclose(y5[:, 1, :3], x[:, 0])  # fed back: F̂_1 = F_0, so the hold persists between truths


def test_shared_normaliser_gives_leader_and_follower_one_range_and_symmetric_torques():
    rng = np.random.default_rng(0)
    seq = rng.normal(size=(50, 6)) * [1, 2, 0.1, 1.5, 2, 0.3] + [0, 0, 0.05, 0.2, 0, -0.05]
    norm = MinMaxNormaliser.fit([seq], 1, shared=True)
    assert np.allclose(norm.minimum[:3], norm.minimum[3:]) and np.allclose(norm.maximum[:3], norm.maximum[3:])
    assert np.isclose(norm.minimum[2], -norm.maximum[2])
    assert norm.maximum[2] == max(np.abs(seq[:, 2]).max(), np.abs(seq[:, 5]).max())
    tau = np.array([[0.0, 0.0, 0.07, 0.0, 0.0, -0.07]])
    z = norm.normalise(tau)
    assert np.isclose(z[0, 5], -z[0, 2])
    assert np.all(norm.normalise(seq) >= -1 - 1e-12) and np.all(norm.normalise(seq) <= 1 + 1e-12)


def test_angle_weight_scales_only_the_angle_targets():
    from bilateral_il.training.trainer import masked_mse, target_weights

    model = BilateralModel(ModelConfig("lstm", "f2fl", 1, {"hidden": 4}))
    w = target_weights(model, 10.0)
    assert w.tolist() == [10, 1, 1, 10, 1, 1] and target_weights(model, 1.0) is None
    pred, target = torch.zeros(1, 1, 6), torch.ones(1, 1, 6)
    valid = torch.ones(1, 1, 6, dtype=torch.bool)
    assert float(masked_mse(pred, target, valid, w)) == (10 + 1 + 1 + 10 + 1 + 1) / 6


def test_upper_residual_applies_to_the_upper_layer_alone():
    from bilateral_il.training.runs import layer_configs

    layers = layer_configs("prop1", "f2fl", 3, {}, {}, upper_residual=True)
    assert layers["upper"][0].residual and not layers["lower"][0].residual
    both = layer_configs("prop2", "f2fl", 3, {}, {}, residual=True)
    assert both["upper"][0].residual and both["lower"][0].residual


def test_upper_task_space_is_a_proposed_i_upper_layer_option():
    from bilateral_il.training.runs import RunError, layer_configs

    layers = layer_configs("prop1", "f2fl", 3, {}, {}, upper_task_space=True)
    assert layers["upper"][0].task_space and not layers["lower"][0].task_space
    assert ModelConfig.from_dict(layers["upper"][0].to_dict()).task_space
    assert "task_space" not in layers["lower"][0].to_dict()  # a joint-space layer's config as before the option
    for model, joints in (("prop2", 3), ("prop1", 2)):
        with pytest.raises(RunError, match="--upper-task-space needs a Proposed I run"):
            layer_configs(model, "f2fl", joints, {}, {}, upper_task_space=True)
