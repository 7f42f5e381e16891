"""tasks: conditions, reference strokes and the automatic success judges."""

from .ink import BOUNCE_GAP_S, BOUNCE_MAX_S, INK_FORCE_N, contact_runs
from .shape import Fit, best_fit, frechet, hausdorff, resample
from .wiping import judge_wiping
from .writing import HAUSDORFF_MAX_MM, JUDGE_VERSION, SIZE_RANGE, LetterJudgement, judge_letters, judge_writing

__all__ = ["BOUNCE_GAP_S", "BOUNCE_MAX_S", "HAUSDORFF_MAX_MM", "INK_FORCE_N", "JUDGE_VERSION", "SIZE_RANGE", "Fit",
           "LetterJudgement", "best_fit", "contact_runs", "frechet", "hausdorff", "judge_letters", "judge_wiping",
           "judge_writing", "resample"]
