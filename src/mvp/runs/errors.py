"""The errors a training run raises for what went wrong inside it (not for bad input)."""

from __future__ import annotations

from mvp.errors import UserError


class RunFolderError(UserError, ValueError):
    """A run folder that cannot be used as asked: a new run into a folder that holds one, a
    resume that would change what cannot change, a folder that cannot be written."""


class NonFiniteLossError(UserError, RuntimeError):
    """A loss, gradient, action or reward became NaN or infinite: training stops before the bad
    values reach a checkpoint, so the last checkpoint is intact (the message says what to try)."""
