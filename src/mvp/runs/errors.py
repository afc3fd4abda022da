"""The errors a training run raises for what went wrong inside it (not for bad input)."""

from __future__ import annotations


class NonFiniteLossError(RuntimeError):
    """A loss, gradient, action or reward became NaN or infinite: training stops before the bad
    values reach a checkpoint, so the last checkpoint is intact (the message says what to try)."""
