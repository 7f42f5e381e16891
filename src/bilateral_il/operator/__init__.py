"""operator: the scripted human of the demonstrations (impedance hand, stroke font, wiping patterns, style)."""

from .demonstration import Task, check_reachable, demonstrate, make_operator
from .font import FONT, check_text, layout
from .hand import ScriptedOperator
from .plan import PHASE_NAMES, PHASES, OperatorConfig, SurfaceFrame, board_frame, paper_frame
from .style import OperatorStyle

__all__ = ["FONT", "OperatorConfig", "OperatorStyle", "PHASES", "PHASE_NAMES", "ScriptedOperator", "SurfaceFrame",
           "Task", "board_frame", "check_reachable", "check_text", "demonstrate", "layout", "make_operator", "paper_frame"]
