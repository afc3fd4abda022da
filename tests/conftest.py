"""Offline test setup: robot models from the shared Menagerie copy when it exists."""

from __future__ import annotations

import os
import pathlib

_SHARED = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "menagerie"
if _SHARED.is_dir():
    os.environ.setdefault("MENAGERIE_ROOT", str(_SHARED))
