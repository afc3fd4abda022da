"""One writer per folder: a run folder (PPO, MAE, supervised, BC), a study folder, a demo or
frame collection, a run's evaluation outputs, is written by one process at a time.

The lock is an advisory `flock` on a file in the folder (`.mvp-lock`, or a named one such as
`.mvp-eval-lock` for a writer that may work beside another), taken before the folder's state is
read; the file holds the holder's pid, host, command and start time, for the message a second
writer gets, and is removed when the holder lets go. The kernel drops the lock when its process
ends however it ends (a kill -9 included), so a killed run never leaves a lock that blocks its
resume: its file stays, unlocked, and the resume takes it over.

Within one process a folder's lock is re-entrant (a run made, closed and resumed in one Python
session, a quick start's stages): only other processes are kept out.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import inspect
import json
import os
import socket
import sys
import time
from collections.abc import Callable
from typing import Any, TypeVar

from mvp.runs.errors import RunFolderError

F = TypeVar("F", bound=Callable[..., Any])

LOCK = ".mvp-lock"
"""The lock file of a folder's writer."""

_HELD: dict[str, tuple[int, int]] = {}
"""This process's locks: lock file (real path) -> (file descriptor, holders)."""


def _holder(path: str) -> str:
    try:
        with open(path) as f:
            info = json.load(f)
    except (OSError, ValueError):
        return "another process"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info.get("since", 0)))
    what = info.get("what", "")
    return (
        f"pid {info.get('pid')} on {info.get('host')}"
        + (f" ({what})" if what else "")
        + f", since {since}"
    )


class FolderLock:
    """The lock of `folder` (made if missing) for `what` (e.g. "mvp train"); a RunFolderError
    names the holder when another process has it. `release()` (or the end of the process) lets
    it go; a `with` block releases at its end."""

    def __init__(self, folder: str, what: str = "", name: str = LOCK):
        # A folder made here for the lock alone is removed again when the lock is let go with
        # nothing else written into it (a run refused before it started leaves no folder).
        self.created = not os.path.isdir(folder)
        os.makedirs(folder, exist_ok=True)
        self.folder = folder
        self.path = os.path.realpath(os.path.join(folder, name))
        self.released = False
        fd, holders = _HELD.get(self.path, (-1, 0))
        if holders:
            _HELD[self.path] = (fd, holders + 1)
            return
        for _ in range(20):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise RunFolderError(
                    f"{folder} is being written by {_holder(self.path)}; wait for it to end (or "
                    "stop it), or give this one another folder"
                ) from None
            except OSError as err:  # a file system without locks: go on unguarded, say so
                os.close(fd)
                print(f"mvp: cannot lock {self.path} ({err}); nothing keeps a second writer out",
                      file=sys.stderr)  # fmt: skip
                self.released = True
                return
            # The holder before us removes the file when it lets go: a lock on a removed file
            # guards nothing, so take the one at the path now.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        else:
            raise RunFolderError(f"could not lock {self.path}: it keeps being replaced")
        info: dict[str, Any] = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "what": what or " ".join(os.path.basename(a) for a in sys.argv[:3]),
            "since": time.time(),
        }
        os.ftruncate(fd, 0)
        os.write(fd, (json.dumps(info) + "\n").encode())
        _HELD[self.path] = (fd, 1)

    def release(self) -> None:
        if self.released:
            return
        self.released = True
        fd, holders = _HELD.get(self.path, (-1, 0))
        if holders > 1:
            _HELD[self.path] = (fd, holders - 1)
        elif holders == 1:
            del _HELD[self.path]
            # Removed while still held (the next writer checks it locked the file at the path),
            # so a folder that was written and let go holds no lock file; a killed holder's
            # file stays, unlocked, and is taken over.
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            os.close(fd)  # closing the descriptor drops the flock
            if self.created:
                with contextlib.suppress(OSError):  # (not empty: something was written)
                    os.rmdir(self.folder)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # (at interpreter shutdown)
            self.release()


def lock_folder(folder: str, what: str = "", name: str = LOCK) -> FolderLock:
    """`FolderLock(folder, what, name)`."""
    return FolderLock(folder, what, name)


def rank0_lock(run_dir: str, what: str) -> FolderLock | None:
    """A training run folder's lock on the process that writes it: rank 0 (under torchrun the
    other ranks neither write nor lock); None without a folder."""
    if not run_dir or int(os.environ.get("RANK", "0")) != 0:
        return None
    return FolderLock(run_dir, what)


def writes_folder(param: str, what: str) -> Callable[[F], F]:
    """Decorate a function that writes the folder given as its argument `param`: it runs
    holding that folder's lock (`FolderLock(folder, what)`)."""

    def decorate(fn: F) -> F:
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def locked(*args: Any, **kwargs: Any) -> Any:
            folder = signature.bind(*args, **kwargs).arguments[param]
            with FolderLock(folder, what):
                return fn(*args, **kwargs)

        return locked  # type: ignore[return-value]

    return decorate
