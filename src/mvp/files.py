"""Atomic file writes: a crash mid-write leaves the old file whole, and a reader (another run, a
concurrent cache builder) never sees a half-written one. And torch's safe load, quiet."""

from __future__ import annotations

import contextlib
import glob
import os
import pathlib
import uuid
import warnings
from collections.abc import Callable
from typing import Any, BinaryIO


def write_atomic(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> None:
    """`write(f)` to a temporary file in `path`'s folder, synced, then renamed to `path`: a
    crash mid-write leaves the old file whole, and a reader never sees a half-written one. The
    file gets the mode a plain open() would give it (0666 less the umask; mkstemp's is 0600)."""

    def write_file(tmp: str) -> None:
        with open(tmp, "wb") as f:
            write(f)

    write_atomic_path(path, write_file)


def write_atomic_path(path: str | os.PathLike, write: Callable[[str], object]) -> None:
    """As `write_atomic`, for writers that open the file themselves: `write(tmp)` creates the
    temporary file named `tmp` (e.g. `h5py.File(tmp, "w")`), which is then synced and renamed."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp"
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # the OS applies the umask
    try:
        write(str(tmp))
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    _remove_stale_temps(path)


def _remove_stale_temps(path: pathlib.Path) -> None:
    """Remove the temporary files of `path` left by writers that were killed mid-write (their
    process is gone); a live writer's (another process writing the same file now) is left."""
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        pid_text = tmp.name[len(path.name) + 2 :].split(".", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """`write_atomic` of UTF-8 text (newlines as given)."""
    write_atomic(path, lambda f: f.write(text.encode()))


def torch_load_weights_only(path: str | os.PathLike, **kwargs: Any) -> Any:
    """`torch.load(path, weights_only=True, **kwargs)` without torch's warning about a pickle
    protocol it did not write (it asks the reader to file an issue with torch): a file that has
    one is foreign or corrupt, and the caller's own error, raised on what torch raises, says so."""
    import torch  # mvp.files is the bottom layer, imported where torch is not needed

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
        return torch.load(path, weights_only=True, **kwargs)
