"""models: recurrent cores (LSTM, MTRNN, CW-RNN, FS-RNN), schemes (F2L, FL2FL, F2FL, upper layers), the goal
input of a hierarchy's lower layer. Pure torch on normalised tensors; no file I/O."""

from .model import CORES, BilateralModel, ModelConfig
from .schemes import GOALS, UPPER, GoalSpec, Scheme, make_scheme

__all__ = ["BilateralModel", "CORES", "GOALS", "GoalSpec", "ModelConfig", "Scheme", "UPPER", "make_scheme"]
