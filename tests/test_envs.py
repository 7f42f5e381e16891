"""The Gymnasium environments: registered, the follower law inside each step, the judge at the end."""

import gymnasium
import numpy as np
import pytest

import bilateral_il.envs  # noqa: F401 (registers the ids)
from bilateral_il.control import preset
from bilateral_il.operator import Task
from bilateral_il.operator.collect import record_episode


def test_registered_and_spaces():
    env = gymnasium.make("bilateral_il/WriteB-v0", duration_s=0.2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9,) and env.action_space.shape == (9,)
    obs2, reward, terminated, truncated, info = env.step(obs)
    assert obs2.shape == (9,) and reward == 0.0 and not truncated
    assert "bilateral_il/Wipe-v0" in gymnasium.registry


def test_replaying_a_demonstration_through_the_env_is_judged_a_success():
    demo = record_episode(Task("write", "L", 1, paper_height_mm=45.0), preset("sim"), np.random.default_rng(5), {})
    env = gymnasium.make("bilateral_il/WriteB-v0", text="L", duration_s=demo.duration_s, perturb=False).unwrapped
    env.q0 = demo.view("follower", "pos")[0]
    env.strokes = [np.array(s) for s in demo.meta["strokes_m"]]
    env.reset(seed=0)
    leader = demo.leader[::20]
    info, t = {}, 0
    done = False
    while not done:
        _, _, done, _, info = env.step(leader[min(t + 1, len(leader) - 1)])
        t += 1
    assert info["is_success"], info["judge"]["reasons"]


def test_the_env_shapes_the_command_as_bil_eval_does():
    """With horizontal_lag_ms the angles sent put the tip where the action of 40 ms before put it horizontally."""
    envs = [gymnasium.make("bilateral_il/WriteB-v0", duration_s=0.4, perturb=False, horizontal_lag_ms=lag)
            for lag in (0.0, 40.0)]
    obs = [env.reset(seed=0)[0] for env in envs]
    action = obs[0].copy()
    for _ in range(10):  # the base joint swings the tip sideways, 10 mrad a model period
        action[0] += 0.01
        obs = [env.step(action)[0] for env in envs]
    plain, lagged = obs
    assert plain[0] - lagged[0] == pytest.approx(0.02, abs=0.005)  # two model periods behind
    assert lagged[0] > action[0] - 0.1  # and still following
    with pytest.raises(ValueError, match=r"horizontal_lag_ms must lie in \[0, 100\], got 500"):
        gymnasium.make("bilateral_il/WriteB-v0", horizontal_lag_ms=500.0)
