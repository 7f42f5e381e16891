"""bilateral-il: bilateral control-based imitation learning (Hayashi, Sakaino, Tsuji, IEEE Access 2022)."""

__version__ = "0.1.0"
