"""A single-line stroke font: every capital letter A-Z as pen strokes, 30 mm tall.

Coordinates are (u, v) in mm on the writing surface: u to the right, v up, origin at the letter's bottom-left.
Each stroke is one pen-down path; a letter's strokes are written in the listed order.
"""

from __future__ import annotations

import numpy as np

LETTER_HEIGHT_MM = 30.0
LETTER_GAP_MM = 8.0
_ARC_STEP_DEG = 5.0


def _line(*points) -> np.ndarray:
    return np.asarray(points, float)


def _arc(cu, cv, ru, rv, a0_deg, a1_deg) -> np.ndarray:
    n = max(2, int(abs(a1_deg - a0_deg) / _ARC_STEP_DEG) + 1)
    a = np.deg2rad(np.linspace(a0_deg, a1_deg, n))
    return np.stack([cu + ru * np.cos(a), cv + rv * np.sin(a)], axis=1)


def _cat(*parts) -> np.ndarray:
    """Join pieces into one path, dropping a repeated joint point."""
    out = [parts[0]]
    for p in parts[1:]:
        out.append(p[1:] if np.allclose(out[-1][-1], p[0]) else p)
    return np.concatenate(out)


_P_BOWL = _cat(_line((0, 30), (10, 30)), _arc(10, 22, 8, 8, 90, -90), _line((10, 14), (0, 14)))

# Letter -> (width in mm, strokes). Heights are LETTER_HEIGHT_MM.
FONT: dict[str, tuple[float, list[np.ndarray]]] = {
    "A": (20, [_line((0, 0), (10, 30), (20, 0)), _line((4, 12), (16, 12))]),
    "B": (18, [_line((0, 30), (0, 0)),
               _cat(_line((0, 30), (10, 30)), _arc(10, 22.5, 7.5, 7.5, 90, -90), _line((10, 15), (0, 15))),
               _cat(_line((0, 15), (10.5, 15)), _arc(10.5, 7.5, 7.5, 7.5, 90, -90), _line((10.5, 0), (0, 0)))]),
    "C": (18, [_arc(11, 15, 11, 15, 50, 310)]),
    "D": (20, [_line((0, 30), (0, 0)), _cat(_line((0, 30), (5, 30)), _arc(5, 15, 15, 15, 90, -90), _line((5, 0), (0, 0)))]),
    "E": (18, [_line((18, 30), (0, 30), (0, 0), (18, 0)), _line((0, 15), (14, 15))]),
    "F": (18, [_line((18, 30), (0, 30), (0, 0)), _line((0, 15), (14, 15))]),
    "G": (22, [_arc(11, 15, 11, 15, 45, 360), _line((22, 15), (12, 15))]),
    "H": (20, [_line((0, 30), (0, 0)), _line((20, 30), (20, 0)), _line((0, 15), (20, 15))]),
    "I": (12, [_line((6, 30), (6, 0)), _line((0, 30), (12, 30)), _line((0, 0), (12, 0))]),
    "J": (18, [_line((4, 30), (18, 30)), _cat(_line((13, 30), (13, 7)), _arc(6.5, 7, 6.5, 7, 0, -180))]),
    "K": (18, [_line((0, 30), (0, 0)), _line((18, 30), (0, 11)), _line((6, 17), (18, 0))]),
    "L": (17, [_line((0, 30), (0, 0), (17, 0))]),
    "M": (24, [_line((0, 0), (0, 30), (12, 10), (24, 30), (24, 0))]),
    "N": (20, [_line((0, 0), (0, 30), (20, 0), (20, 30))]),
    "O": (22, [_arc(11, 15, 11, 15, 90, 450)]),
    "P": (18, [_line((0, 0), (0, 30)), _P_BOWL]),
    "Q": (22, [_arc(11, 15, 11, 15, 90, 450), _line((13, 7), (22, -2))]),
    "R": (19, [_line((0, 0), (0, 30)), _P_BOWL, _line((8, 14), (19, 0))]),
    "S": (20, [_cat(_arc(10, 22.5, 10, 7.5, 30, 270), _arc(10, 7.5, 10, 7.5, 90, -150))]),
    "T": (20, [_line((0, 30), (20, 30)), _line((10, 30), (10, 0))]),
    "U": (20, [_cat(_line((0, 30), (0, 10)), _arc(10, 10, 10, 10, 180, 360), _line((20, 10), (20, 30)))]),
    "V": (20, [_line((0, 30), (10, 0), (20, 30))]),
    "W": (26, [_line((0, 30), (6.5, 0), (13, 20), (19.5, 0), (26, 30))]),
    "X": (20, [_line((0, 30), (20, 0)), _line((20, 30), (0, 0))]),
    "Y": (20, [_line((0, 30), (10, 15)), _line((20, 30), (10, 15), (10, 0))]),
    "Z": (20, [_line((0, 30), (20, 30), (0, 0), (20, 0))]),
}


def path_length(path: np.ndarray) -> float:
    """Length of a polyline (N, d)."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def check_text(text: str) -> str:
    """Upper-case the text; ValueError naming any character the font lacks."""
    if not text:
        raise ValueError("text is empty: expected at least one letter A-Z")
    bad = sorted({c for c in text.upper() if c not in FONT})
    if bad:
        raise ValueError(f"text {text!r} has characters the stroke font lacks: {''.join(bad)!r} (valid: A-Z)")
    return text.upper()


def layout(text: str, scale: float = 1.0) -> list[list[np.ndarray]]:
    """Per letter, its strokes in metres, laid out left to right and centred on (0, 0)."""
    text = check_text(text)
    s = scale / 1000.0
    widths = [FONT[c][0] for c in text]
    total = sum(widths) + LETTER_GAP_MM * (len(text) - 1)
    u0 = -total / 2
    letters = []
    for c, w in zip(text, widths):
        letters.append([(stroke + [u0, -LETTER_HEIGHT_MM / 2]) * s for stroke in FONT[c][1]])
        u0 += w + LETTER_GAP_MM
    return letters
