"""mvp: Masked Visual Pre-training for Motor Control, and the PixMC benchmark on MuJoCo."""

from __future__ import annotations

__version__ = "0.1.0"
