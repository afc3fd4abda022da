"""The base of the errors that say what the user asked for went wrong, and what to do.

The `mvp` command prints such an error (and a ValueError or OSError: a bad value, a missing or
unwritable file) as one line and exits with status 1; any other exception is a bug and keeps its
traceback. `--debug` (anywhere on the command line) or MVP_DEBUG=1 shows the traceback always.
"""

from __future__ import annotations


class UserError(Exception):
    """An error in the input (a name, a file, a run folder, a setting), with a message that
    names it and says what to do."""


class CheckpointError(UserError, RuntimeError):
    """A checkpoint is missing, unreadable, or belongs to another task or setup."""
