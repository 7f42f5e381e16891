"""sim: the MuJoCo world of two Touch-class arms, one 1 ms tick under the 4ch controller, ground truth."""

from .kinematics import forward, inverse, jacobian
from .rig import ENCODER_RESOLUTION_RAD, PHYSICS, Hand, Rig
from .scene import PAPER_HEIGHT_RANGE_MM, TILT_RANGE_DEG, SceneConfig, build_mjcf, build_model, check_range

__all__ = ["ENCODER_RESOLUTION_RAD", "Hand", "PAPER_HEIGHT_RANGE_MM", "PHYSICS", "Rig", "SceneConfig",
           "TILT_RANGE_DEG", "build_mjcf", "build_model", "check_range", "forward", "inverse"]
