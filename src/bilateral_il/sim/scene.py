"""MJCF builder: two Touch-class 3-DOF arms (leader with a stylus, follower with a pen or an eraser) and a scene.

Geometry follows spec-bilateral-sim §5.2 (Touch kinematics from the public Omni URDF, prototype masses) and §6
(compliant paper pad on a slide joint, tilted board, collision filtering so that only the follower's tool touches
the scene). Everything is SI; the user-facing conditions carry their unit in their name.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

UPPER_ARM_M = 0.134
FOREARM_M = 0.133
TOOL_TIP_M = 0.034  # pen tip site beyond the forearm end (spec §5.2)
SHOULDER_HEIGHT_M = 0.22  # table top is z = 0; chosen so paper heights 20-70 mm sit mid-workspace
LEADER_OFFSET_M = np.array([0.0, 0.8, 0.0])  # leader base relative to follower base; arms never meet
START_POSE_RAD = np.array([0.0, 0.05, 1.25])  # spec §5.2 q0
JOINT_RANGE_RAD = np.array([[-0.98, 0.98], [-0.5, 1.3], [0.2, 2.4]])
TORQUE_LIMIT_NM = 0.45  # Touch peak force 3.3 N x 0.13 m (spec §5.2)
PAPER_HEIGHT_RANGE_MM = (15.0, 80.0)  # letters reachable within the joint ranges below the 90 mm hover height
TILT_RANGE_DEG = (0.0, 25.0)  # far side raised; the eraser pad is flat at 10 deg
PAPER_CENTER_XY_M = np.array([0.175, 0.0])  # where the arm's tip sits at the start pose
PAPER_HALF_SIZE_M = 0.08  # a 160 x 160 mm sheet (spec §6.3)
BOARD_CENTER_M = np.array([0.17, 0.0, 0.045])  # a point of the board's surface, whatever its tilt
BOARD_HALF_SIZE_M = 0.1
PAD_STIFFNESS_N_PER_M = 3000.0
PAD_DAMPING_NS_PER_M = 20.0
# The board's compliance along its normal stands for the eraser's felt (and the board's mount). Together with a
# contact time constant of 20 ms it keeps a sliding tool from hopping: with 4 ms and a rigid board a pen lost
# contact on 1.4 % and an eraser (μ 0.8) on 5-9 % of its sliding ticks, from stick-slip.
BOARD_STIFFNESS_N_PER_M = 2000.0
BOARD_DAMPING_NS_PER_M = 20.0
SURFACE_SOLREF = "0.02 1"
PEN_FRICTION = 0.3
ERASER_FRICTION = 0.8
ERASER_HALF_M = np.array([0.012, 0.010, 0.020])  # 24 x 20 x 40 mm box
ERASER_PAD_M = 0.004  # felt pad half-thickness
ERASER_FACE_TILT_DEG = 10.0  # mid of the trained tilts 0-20 deg: at most 10 deg off flat, an edge contact


@dataclass(frozen=True)
class SceneConfig:
    """What the world holds. Exactly one of paper_height_mm (pen) and tilt_deg (eraser) is set."""

    paper_height_mm: float | None = None
    """Height of the paper's top surface above the table [mm]; selects the pen and the paper pad."""
    tilt_deg: float | None = None
    """Board tilt about the world y axis [deg]; selects the eraser and the board."""
    pad_stiffness_n_per_m: float = PAD_STIFFNESS_N_PER_M
    """Paper pad stiffness [N/m] (spec §6.3 A)."""
    friction: float | None = None
    """Tool-surface Coulomb friction; None takes the tool's default (pen 0.3, eraser 0.8)."""

    def __post_init__(self):
        if (self.paper_height_mm is None) == (self.tilt_deg is None):
            raise ValueError(f"set exactly one of paper_height_mm ({self.paper_height_mm}) and tilt_deg ({self.tilt_deg})")
        if self.paper_height_mm is not None:
            check_range("paper height", self.paper_height_mm, PAPER_HEIGHT_RANGE_MM, "mm")
        if self.tilt_deg is not None:
            check_range("tilt", self.tilt_deg, TILT_RANGE_DEG, "deg")

    @property
    def tool(self) -> str:
        return "pen" if self.paper_height_mm is not None else "eraser"

    @property
    def surface_friction(self) -> float:
        if self.friction is not None:
            return self.friction
        return PEN_FRICTION if self.tool == "pen" else ERASER_FRICTION


def check_range(name: str, value: float, valid: tuple[float, float], unit: str) -> None:
    """Raise a ValueError that names the quantity, its value and the valid range."""
    if not np.isfinite(value) or not valid[0] <= value <= valid[1]:
        raise ValueError(f"{name} {value:g} {unit} is out of range: valid is {valid[0]:g} to {valid[1]:g} {unit}")


def _arm_xml(prefix: str, base: np.ndarray, tool_xml: str) -> str:
    """One RRR chain: yaw j1 about z, shoulder j2 and elbow j3 about y (positive pitches the link down)."""
    x, y, _ = base
    pedestal = SHOULDER_HEIGHT_M - 0.125  # waist 0.09 above the base, shoulder 0.035 above the waist (URDF)
    lo, hi = JOINT_RANGE_RAD[:, 0], JOINT_RANGE_RAD[:, 1]
    return f"""
    <body name="{prefix}_base" pos="{x} {y} {pedestal}">
      <geom type="cylinder" size="0.04 {pedestal / 2}" pos="0 0 {-pedestal / 2}" rgba=".3 .3 .3 1"/>
      <body name="{prefix}_yaw" pos="0 0 0.09">
        <joint name="{prefix}_j1" axis="0 0 1" range="{lo[0]} {hi[0]}"/>
        <geom type="cylinder" size="0.02 0.015" mass="0.05" rgba=".5 .5 .5 1"/>
        <body name="{prefix}_upper" pos="0 0 0.035">
          <joint name="{prefix}_j2" axis="0 1 0" range="{lo[1]} {hi[1]}"/>
          <geom type="capsule" fromto="0 0 0 {UPPER_ARM_M} 0 0" size="0.008" mass="0.045" rgba=".8 .8 .8 1"/>
          <body name="{prefix}_fore" pos="{UPPER_ARM_M} 0 0">
            <joint name="{prefix}_j3" class="elbow" axis="0 1 0" range="{lo[2]} {hi[2]}"/>
            <geom type="capsule" fromto="0 0 0 {FOREARM_M} 0 0" size="0.006" mass="0.035" rgba=".8 .8 .8 1"/>
            <body name="{prefix}_tool" pos="{FOREARM_M} 0 0">
              {tool_xml}
              <site name="{prefix}_tip" pos="{TOOL_TIP_M} 0 0" size="0.002"/>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def _tool_xml(tool: str, mu: float = 1.0) -> str:
    """The tool welded to the forearm end (the Touch gimbal treated as clamped, spec §5.2).

    MuJoCo takes the larger friction of the two geoms in contact, so the tool carries the surface's μ too."""
    if tool == "stylus":
        return '<geom type="capsule" fromto="0 0 0 0.03 0 0" size="0.004" mass="0.008" rgba=".2 .2 .8 1"/>'
    if tool == "pen":  # a non-colliding shaft and a sphere tip whose bottom is the tip site (sphere-box is robust)
        return (f'<geom type="capsule" fromto="0 0 0 {TOOL_TIP_M - 0.002} 0 0" size="0.003" mass="0.007" rgba=".1 .1 .1 1"/>'
                f'<geom name="tool" type="sphere" pos="{TOOL_TIP_M - 0.001} 0 0" size="0.001" mass="0.001"'
                f' rgba=".1 .1 .1 1" contype="1" condim="3" friction="{mu} 0.005 0.0001"/>')
    # The eraser block's long axis runs along the forearm, pitched so that at the start pose its face lies flat on a
    # board tilted by ERASER_FACE_TILT_DEG. It touches through a flat ellipsoid under that face (36 mm radius of
    # curvature): a felt pad that rocks onto the board at any tilt instead of jamming on a box edge.
    hx, hy, hz = ERASER_HALF_M
    pitch = np.pi / 2 - np.deg2rad(ERASER_FACE_TILT_DEG) - (START_POSE_RAD[1] + START_POSE_RAD[2])
    axis = np.array([np.cos(pitch), 0.0, np.sin(pitch)])  # the block's axis in the tool frame
    tip = np.array([TOOL_TIP_M, 0.0, 0.0])
    block, pad = tip - (hz + ERASER_PAD_M) * axis, tip - ERASER_PAD_M * axis
    return (f'<geom type="box" size="{hz} {hy} {hx}" pos="{block[0]} 0 {block[2]}" euler="0 {pitch} 0" mass="0.009"'
            ' rgba=".9 .9 .2 1"/>'
            f'<geom name="tool" type="ellipsoid" size="{ERASER_PAD_M} {hy} {hx}" pos="{pad[0]} 0 {pad[2]}"'
            f' euler="0 {pitch} 0" mass="0.001" rgba=".3 .3 .9 1" contype="1" condim="3" friction="{mu} 0.005 0.0001"/>')


def build_mjcf(cfg: SceneConfig, with_leader: bool = True) -> str:
    """The whole world as an MJCF string (radians throughout, spec §12 point 1).

    The leader comes first, so qpos[0:6] and ctrl[0:6] are [leader j1..j3, follower j1..j3]; in autonomous
    operation the leader is left out (spec §4.2) and the follower takes qpos[0:3].
    """
    mu = cfg.surface_friction
    if cfg.tool == "pen":
        h = cfg.paper_height_mm / 1000.0
        surface = f"""
    <body name="paper" pos="{PAPER_CENTER_XY_M[0]} {PAPER_CENTER_XY_M[1]} {h}">
      <joint name="paper_slide" type="slide" axis="0 0 1" stiffness="{cfg.pad_stiffness_n_per_m}"
             damping="{PAD_DAMPING_NS_PER_M}" range="-0.01 0.01" limited="true"/>
      <geom name="paper" type="box" size="{PAPER_HALF_SIZE_M} {PAPER_HALF_SIZE_M} 0.002" pos="0 0 -0.002" mass="0.02" rgba="1 1 1 1"
            conaffinity="1" friction="{mu} 0.005 0.0001" solref="{SURFACE_SOLREF}" solimp="0.95 0.99 0.001"/>
    </body>"""
    else:
        surface = f"""
    <body name="board" pos="{BOARD_CENTER_M[0]} {BOARD_CENTER_M[1]} {BOARD_CENTER_M[2]}" euler="0 {-np.deg2rad(cfg.tilt_deg)} 0">
      <joint name="board_slide" type="slide" axis="0 0 1" stiffness="{BOARD_STIFFNESS_N_PER_M}"
             damping="{BOARD_DAMPING_NS_PER_M}" range="-0.01 0.01"/>
      <geom name="board" type="box" mass="0.05" size="{BOARD_HALF_SIZE_M} {BOARD_HALF_SIZE_M} 0.005" pos="0 0 -0.005" rgba=".95 .95 .95 1"
            conaffinity="1" friction="{mu} 0.005 0.0001" solref="{SURFACE_SOLREF}" solimp="0.95 0.99 0.001"/>
    </body>"""
    arms = ("leader", "follower") if with_leader else ("follower",)
    actuators = "\n".join(
        f'    <motor name="{p}_m{i}" joint="{p}_j{i}" ctrlrange="{-TORQUE_LIMIT_NM} {TORQUE_LIMIT_NM}"/>'
        for p in arms for i in (1, 2, 3))
    # Only the follower's tool (contype 1) collides, and only with the surface (conaffinity 1), spec §6.3.
    return f"""<mujoco model="bilateral_touch">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" jacobian="dense" gravity="0 0 -9.81"/>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint type="hinge" armature="6e-4" damping="1e-3" frictionloss="2e-3"/>
    <default class="elbow"><joint armature="3e-4"/></default>
  </default>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.5 1 0.01" rgba=".4 .4 .45 1"/>
    {_arm_xml("leader", LEADER_OFFSET_M, _tool_xml("stylus")) if with_leader else ""}
    {_arm_xml("follower", np.zeros(3), _tool_xml(cfg.tool, mu))}
    {surface}
  </worldbody>
  <actuator>
{actuators}
  </actuator>
</mujoco>"""


def build_model(cfg: SceneConfig, with_leader: bool = True) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg, with_leader))
