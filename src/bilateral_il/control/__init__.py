"""control: the per-tick laws of a 4ch bilateral rig, in pure numpy (no simulator import)."""

from .arm_model import ArmModel
from .gains import PRESETS, Gains, preset
from .laws import AutonomousController, BilateralController, FourChannelLaw, GravityCompensation
from .observers import ObservedJoints

__all__ = ["ArmModel", "AutonomousController", "BilateralController", "FourChannelLaw", "Gains", "GravityCompensation", "ObservedJoints",
           "PRESETS", "preset"]
