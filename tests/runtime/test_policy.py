"""The run-time feeding of a hierarchy's upper layer (one, or an ensemble), and a lower layer driven by a recorded
trajectory."""

import json
import shutil

import numpy as np
import pytest
import torch

from bilateral_il.cli import main
from bilateral_il.runtime.policy import Policy, PolicyError, member_checkpoint


class Probe(torch.nn.Module):
    """A core that records its inputs and predicts 100 + t in every channel."""

    def __init__(self, d_out):
        super().__init__()
        self.d_out, self.seen = d_out, []

    def init_state(self, batch):
        return (torch.zeros(batch, 1),)

    def step(self, x, state, t):
        self.seen.append((t, x.clone()))
        return torch.full((x.shape[0], self.d_out), 100.0 + t), state


@pytest.fixture(scope="module")
def prop1_run(small_write_dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "p1"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--out", str(run), "--quiet"]) == 0
    return run


@pytest.mark.parametrize("every", [1, 3])
def test_upper_reads_the_measured_state_every_nth_refresh(prop1_run, every):
    policy = Policy(prop1_run, upper_measure_every=every)
    policy.uppers[0].model.core = Probe(9)
    follower = np.full(9, 0.01)
    for t in range(20 * 7):
        policy.step(follower, t)
    seen = policy.uppers[0].model.core.seen
    assert [t for t, _ in seen] == list(range(7))  # one upper step per 20 model steps, on its own counter
    measured = torch.as_tensor(policy.lower.norm.normalise(np.r_[follower, np.zeros(9)])[:9], dtype=torch.float32)
    for k, x in seen:
        expected = measured if k % every == 0 else torch.full((9,), 100.0 + (k - 1))
        assert torch.allclose(x[0], expected), (every, k)


def test_a_recorded_trajectory_drives_a_proposed_i_lower_layer(prop1_run):
    trajectory = np.linspace(0, 0.5, 100)[:, None] * np.ones(9)  # (T, follower channels)
    policy = Policy(prop1_run, drive_lower_with=trajectory)
    assert policy.uppers == []
    policy.step(np.zeros(9), 0)
    full = np.r_[trajectory[20], np.zeros(9)]
    assert np.allclose(policy._goal, policy.lower.norm.normalise(full)[:9])  # F(t_r + 20) at t_r = 0
    for t in range(1, 41):
        policy.step(np.zeros(9), t)
    assert np.allclose(policy._goal, policy.lower.norm.normalise(np.r_[trajectory[60], np.zeros(9)])[:9])
    with pytest.raises(PolicyError, match="follower state"):
        Policy(prop1_run, drive_lower_with=trajectory[:, :3])
    with pytest.raises(PolicyError, match=">= 1"):
        Policy(prop1_run, upper_measure_every=0)


def test_a_goal_floor_lifts_a_goal_under_the_touching_tip(prop1_run):
    from bilateral_il.sim import forward, inverse, jacobian

    q = inverse(np.array([0.19, 0.01, 0.060]))  # the follower's tip on paper at 60 mm
    goal_q = inverse(np.array([0.192, 0.012, 0.052]))  # a goal 8 mm under it
    trajectory = np.zeros((100, 9))
    trajectory[:, 0::3] = goal_q
    follower = np.zeros(9)
    follower[0::3] = q
    policy = Policy(prop1_run, drive_lower_with=trajectory, goal_floor_mm=0.5)
    seen = []
    step = policy.lower.step
    policy.lower.step = lambda s, goal=None, previous=None: seen.append(goal.copy()) or step(s, goal, previous)

    def goal_tip(goal):
        full = np.zeros(18)
        full[:9] = goal
        return forward(policy.lower.norm.denormalise(full)[0:9:3])

    for force_n, expected_z in ((0.0, 0.052), (0.5, 0.0595)):  # in the air, then pressing with 0.5 N
        follower[2::3] = -jacobian(q).T @ np.array([0.0, 0.0, force_n])  # the reaction torques of that force
        policy.step(follower, 0)
        np.testing.assert_allclose(goal_tip(seen[-1]), [0.192, 0.012, expected_z], atol=1e-6)
        np.testing.assert_allclose(seen[-1][1::3], policy._goal[1::3])  # velocities and torques as set
        np.testing.assert_allclose(policy.goal_tip(), [0.192, 0.012, 0.052], atol=1e-6)  # the goal as set, unfloored
    trajectory[:, 0::3] = inverse(np.array([0.192, 0.012, 0.068]))  # a lift: the goal above the tip stays
    lifting = Policy(prop1_run, drive_lower_with=trajectory, goal_floor_mm=0.5)
    lifting.step(follower, 0)
    np.testing.assert_allclose(goal_tip(lifting._goals_on_paper(follower)[0]), [0.192, 0.012, 0.068], atol=1e-6)
    with pytest.raises(PolicyError, match=">= 0 mm"):
        Policy(prop1_run, goal_floor_mm=-1.0)
    with pytest.raises(PolicyError, match="with a goal set"):
        Policy(prop1_run).goal_tip()  # no step yet


def test_eval_can_select_checkpoints_of_the_upper_layer(prop1_run, tmp_path):
    from bilateral_il.control import preset
    from bilateral_il.evaluation.evaluate import evaluate

    info = evaluate(prop1_run, [{"paper_height_mm": 45.0}], 1, 0, tmp_path / "e", preset("sim"), [1], progress=False,
                    checkpoints_of="upper")
    assert info["checkpoints_of"] == "upper" and info["per_episode"][0]["checkpoint"] == 1
    with pytest.raises(PolicyError, match="upper.*epoch-000007.pt: no such checkpoint"):
        evaluate(prop1_run, [{"paper_height_mm": 45.0}], 1, 0, tmp_path / "f", preset("sim"), [7], progress=False,
                 checkpoints_of="upper")


def _each_member_alone(run, name, tmp_path):
    """Policies of copies of the run, each with one member of its `name` ensemble as that layer."""
    manifest = json.loads((run / "config.json").read_text())
    alone = []
    for member in manifest["layers"][name]:
        one = tmp_path / member
        shutil.copytree(run, one)
        (one / "config.json").write_text(json.dumps(manifest | {"layers": manifest["layers"] | {name: member}}))
        alone.append(Policy(one))
    return alone


def test_an_upper_ensemble_averages_its_members_goals(small_write_dataset, tmp_path):
    run = tmp_path / "ens"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--upper-ensemble", "2", "--seed", "5", "--out", str(run), "--quiet"]) == 0
    manifest = json.loads((run / "config.json").read_text())
    assert manifest["layers"]["upper"] == ["upper", "upper-seed6"]
    assert json.loads((run / "upper-seed6" / "config.json").read_text())["train"]["seed"] == 6
    alone = _each_member_alone(run, "upper", tmp_path)
    ensemble = Policy(run)
    rng = np.random.default_rng(0)
    for t in range(0, 61):
        follower = rng.normal(0.0, 0.1, 9)
        commands = [p.step(follower, t) for p in (ensemble, *alone)]
        if t % 20 == 0:
            assert not np.allclose(alone[0]._goal, alone[1]._goal)  # two seeds, two upper layers
            assert np.allclose(ensemble._goal, (alone[0]._goal + alone[1]._goal) / 2)
    assert all(np.isfinite(c).all() for c in commands)


def test_an_ensemble_member_without_the_checkpoint_runs_at_its_nearest(small_write_dataset, tmp_path):
    run = tmp_path / "ens"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--upper-epochs", "3", "--checkpoint-every", "1", "--upper-ensemble", "2",
                 "--seed", "5", "--out", str(run), "--quiet"]) == 0
    (run / "upper-seed6" / "checkpoints" / "epoch-000003.pt").unlink()  # as if its time budget ended it at 2
    assert [member_checkpoint(run / "upper-seed6", c) for c in (None, 1, 3, 7)] == [None, 1, 2, 2]
    assert member_checkpoint(run / "upper", 3) == 3
    ensemble = Policy(run, upper_checkpoint=3)
    own = [torch.load(run / m / "checkpoints" / f"epoch-00000{e}.pt", weights_only=False)["model"]
           for m, e in (("upper", 3), ("upper-seed6", 2))]
    for layer, state in zip(ensemble.uppers, own):
        assert all(torch.equal(v, state[k]) for k, v in layer.model.state_dict().items())
    with pytest.raises(PolicyError, match="epoch-000009.pt: no such checkpoint"):  # the first member's is exact
        Policy(run, upper_checkpoint=9)


def test_a_lower_ensemble_averages_its_members_commands(small_write_dataset, tmp_path):
    run = tmp_path / "ens"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--lower-ensemble", "2", "--seed", "5", "--out", str(run), "--quiet"]) == 0
    manifest = json.loads((run / "config.json").read_text())
    assert manifest["layers"] == {"upper": "upper", "lower": ["lower", "lower-seed6"]}
    assert json.loads((run / "lower-seed6" / "config.json").read_text())["train"]["seed"] == 6
    alone = _each_member_alone(run, "lower", tmp_path)
    ensemble = Policy(run)
    rng = np.random.default_rng(0)
    for t in range(0, 41):
        follower = rng.normal(0.0, 0.1, 9)
        commands = [p.step(follower, t) for p in (ensemble, *alone)]
        assert not np.allclose(commands[1], commands[2])  # two seeds, two lower layers
        assert np.allclose(commands[0], (commands[1] + commands[2]) / 2, atol=1e-12)
    # reused elsewhere (--lower-from), the ensemble comes along
    other = tmp_path / "reused"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--upper-hidden", "4",
                 "--lower-from", str(run), "--out", str(other), "--quiet"]) == 0
    assert json.loads((other / "config.json").read_text())["layers"]["lower"] == ["lower", "lower-seed6"]
    assert (other / "lower-seed6" / "last.pt").exists()


def test_a_task_space_upper_layer_reads_the_tip_and_sets_joint_space_goals(small_write_dataset, tmp_path):
    from bilateral_il.sim.kinematics import forward
    from bilateral_il.training.data import joint_space, task_space

    run = tmp_path / "task"
    assert main(["train", "--data", str(small_write_dataset), "--model", "prop1", "--epochs", "1", "--hidden", "4",
                 "--upper-hidden", "4", "--upper-task-space", "--out", str(run), "--quiet"]) == 0
    upper_norm = json.loads((run / "upper" / "normaliser.json").read_text())
    assert upper_norm["channels"][:3] == ["follower.tip.x.pos", "follower.tip.x.vel", "follower.tip.x.force"]
    lower_cfg = json.loads((run / "lower" / "config.json").read_text())["model"]
    assert "task_space" not in lower_cfg  # the lower layer stays in joint space, its config as before the option
    # the upper layer's ranges are the tip's: z spans the descent from the 90 mm hover to the paper
    z = upper_norm["min"][6], upper_norm["max"][6]
    assert 0.03 < z[0] < 0.05 and 0.08 < z[1] < 0.10, z
    policy = Policy(run)
    upper = policy.uppers[0]
    assert upper.task_space and not policy.lower.task_space
    upper.model.core = Probe(9)
    q = np.array([0.05, 0.35, 1.1])
    follower = np.zeros(9)
    follower[0::3], follower[1::3], follower[2::3] = q, [0.02, -0.01, 0.03], [0.01, -0.02, 0.01]
    policy.step(follower, 0)
    (t, x), = upper.model.core.seen
    tip = task_space(follower, 3)
    assert np.allclose(tip[0::3], forward(q))
    assert torch.allclose(x[0], torch.as_tensor(upper.norm.normalise(np.r_[tip, np.zeros(9)])[:9], dtype=torch.float32))
    predicted = upper.norm.denormalise(np.full(9, 100.0), list(range(9)))  # the probe's output, in the tip's units
    with pytest.raises(ValueError, match="out of the arm's reach"):  # 100 normalised: far out of reach
        joint_space(predicted, 3)
    assert np.allclose(policy._goal, policy.lower.norm.normalise(np.r_[follower, np.zeros(9)])[:9])  # so: hold
    # a prediction within reach comes back through the inverse kinematics
    within = upper.norm.normalise(np.r_[task_space(follower * 1.1, 3), np.zeros(9)])[:9]
    upper.model.core = Probe(9)
    upper.model.core.step = lambda x_, state, t_: (torch.as_tensor(within, dtype=torch.float32)[None], state)
    policy.reset()
    policy.step(follower, 0)
    assert np.allclose(policy._goal, policy.lower.norm.normalise(np.r_[follower * 1.1, np.zeros(9)])[:9], atol=1e-5)


def test_task_space_is_tip_position_velocity_and_force():
    from bilateral_il.sim.kinematics import forward, jacobian
    from bilateral_il.training.data import joint_space, task_space

    q, w, f = np.array([0.2, 0.5, 1.3]), np.array([0.3, -0.4, 0.2]), np.array([0.1, -0.2, 0.6])
    tau = jacobian(q).T @ f  # the torques that hold the force f at the tip
    arm = np.zeros(9)
    arm[0::3], arm[1::3], arm[2::3] = q, w, tau
    tip = task_space(arm, 3)
    dt = 1e-7  # the tip's velocity by a finite difference of the forward kinematics
    assert np.allclose(tip[0::3], forward(q)) and np.allclose(tip[1::3], (forward(q + w * dt) - forward(q)) / dt)
    assert np.allclose(tip[2::3], f)
    both = np.stack([np.r_[arm, arm], np.r_[arm * 0.9, arm]])  # (T, both arms)
    assert np.allclose(joint_space(task_space(both, 3), 3), both)
    with pytest.raises(ValueError, match="3-joint arm"):
        task_space(np.zeros(6), 2)
