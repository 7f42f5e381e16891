"""The MuJoCo world: units, kinematics, identification, collision filtering, the tick and its ground truth."""

import mujoco
import numpy as np
import pytest

from bilateral_il.control import preset
from bilateral_il.sim import ENCODER_RESOLUTION_RAD, Rig, SceneConfig, build_model, forward, inverse, jacobian
from bilateral_il.sim.identify import identify_arm
from bilateral_il.sim.scene import JOINT_RANGE_RAD, START_POSE_RAD


def test_joint_ranges_are_radians():
    m = build_model(SceneConfig(paper_height_mm=45))
    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "follower_j3")
    np.testing.assert_allclose(m.jnt_range[j], JOINT_RANGE_RAD[2])
    assert m.opt.timestep == 0.001 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_forward_kinematics_matches_mujoco_and_inverse_roundtrips():
    m = build_model(SceneConfig(paper_height_mm=45))
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "follower_tip")
    for q in ([0.0, 0.05, 1.25], [0.3, -0.2, 1.6], [-0.5, 0.4, 0.9]):
        d.qpos[3:6] = q
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(forward(np.array(q)), d.site_xpos[site], atol=1e-12)
        np.testing.assert_allclose(inverse(forward(np.array(q))), q, atol=1e-9)
    # spec §5.2: q0 puts the tip 0.178 m ahead of the base and 0.168 m below the shoulder
    p = forward(START_POSE_RAD)
    assert p[0] == pytest.approx(0.178, abs=1e-3)
    with pytest.raises(ValueError, match="reach"):
        inverse(np.array([0.5, 0.0, 0.0]))


def test_jacobian_matches_mujoco():
    m = build_model(SceneConfig(paper_height_mm=45))
    d = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "follower_tip")
    jacp = np.zeros((3, m.nv))
    for q in ([0.0, 0.05, 1.25], [0.3, -0.2, 1.6], [-0.5, 0.4, 0.9]):
        d.qpos[3:6] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_jacSite(m, d, jacp, None, site)
        np.testing.assert_allclose(jacobian(np.array(q)), jacp[:, 3:6], atol=1e-12)


def test_identified_gravity_model_is_exact():
    m = build_model(SceneConfig(paper_height_mm=45))
    arm = identify_arm(m, "follower")
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    out = np.zeros(3)
    for _ in range(10):
        q = rng.uniform(JOINT_RANGE_RAD[:, 0], JOINT_RANGE_RAD[:, 1])
        d.qpos[3:6] = q
        mujoco.mj_forward(m, d)
        arm.gravity_torque(q, out)
        np.testing.assert_allclose(out, d.qfrc_bias[3:6], atol=1e-12)
    # J_n = diag M(q0) ≈ spec §5.2 [1.66e-3, 2.04e-3, 0.69e-3]; ours carries the 23 mm of tool at the tip
    np.testing.assert_allclose(arm.nominal_inertia, [1.9e-3, 2.3e-3, 0.69e-3], rtol=0.1)


def test_only_the_follower_tool_collides():
    m = build_model(SceneConfig(tilt_deg=10))
    colliding = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom) if m.geom_contype[g]]
    assert colliding == ["tool"]
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom) if m.geom_conaffinity[g]] == ["board"]


@pytest.mark.parametrize("kw, match", [(dict(paper_height_mm=900), "paper height 900 mm is out of range"),
                                       (dict(tilt_deg=60), "tilt 60 deg"),
                                       (dict(paper_height_mm=45, tilt_deg=10), "exactly one")])
def test_scene_rejects_bad_conditions(kw, match):
    with pytest.raises(ValueError, match=match):
        SceneConfig(**kw)


class Push:
    def __init__(self, f):
        self.f = np.asarray(f, float)

    def force(self, rig, out):
        out[:] = self.f


def test_static_push_rfob_and_ground_truth_agree():
    """The hand pushes the stylus down; the follower's pen presses the paper with the same force (4ch), and the
    follower's RFOB matches −J_cᵀf_c from the constraint solution."""
    rig = Rig(SceneConfig(paper_height_mm=45), preset("sim"))
    push = Push([0, 0, -0.5])
    for _ in range(2500):
        rig.tick(push)
    assert rig.normal_force_n == pytest.approx(0.5, rel=0.02)
    obs = rig.controller.observers
    np.testing.assert_allclose(obs.tau_reac[3:], rig.reaction_torque_true, atol=2e-3)
    np.testing.assert_allclose(obs.tau_reac[:3] + obs.tau_reac[3:], 0.0, atol=2e-3)


def test_encoder_quantisation_and_torque_limit():
    rig = Rig(SceneConfig(paper_height_mm=45), preset("sim"), "autonomous")
    rig.controller.command[1::3] = [30.0, -30.0, 60.0]  # a fast velocity command saturates the motors
    for _ in range(20):
        rig.tick()
    q = rig.theta_measured / ENCODER_RESOLUTION_RAD
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    assert np.all(np.abs(rig.data.ctrl[:3]) <= 0.45 + 1e-12)
    assert np.any(np.abs(rig.data.ctrl[:3]) >= 0.45 - 1e-9)


def test_autonomous_follower_holds_a_commanded_pose():
    rig = Rig(SceneConfig(paper_height_mm=20), preset("sim"), "autonomous")
    target = START_POSE_RAD + [0.1, -0.05, 0.05]
    rig.controller.command[0::3] = target
    for _ in range(1500):
        rig.tick()
    np.testing.assert_allclose(rig.theta_measured, target, atol=2e-3)


def test_sensor_noise_is_seeded():
    def run(seed):
        rig = Rig(SceneConfig(paper_height_mm=45), preset("sim"), sensor_noise_rad=1e-3, rng=np.random.default_rng(seed))
        for _ in range(200):
            rig.tick(Push([0, 0, -0.2]))
        return rig.data.qpos[:6].copy()
    np.testing.assert_array_equal(run(1), run(1))
    assert not np.array_equal(run(1), run(2))
    with pytest.raises(ValueError, match="rng"):
        Rig(SceneConfig(paper_height_mm=45), preset("sim"), sensor_noise_rad=1e-3)
