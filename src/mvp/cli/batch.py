"""`python -m mvp.cli.batch '[[LOG, [["train", ...], ["eval", ...]]], ...]'`: run `mvp` commands
one after the other in one process (a study's runs, mvp.study.execute: one interpreter start
instead of one per command), each job's output (Python's and native code's: file descriptors 1
and 2) appended to its LOG; exits with the first failing command's status. Not a command of its
own."""

from __future__ import annotations

import json
import sys


def die_with_parent() -> None:
    """Get SIGTERM when the study process that started this one dies (Linux), so that a killed
    study does not leave its runs going on; if it died already, stop now."""
    import contextlib
    import ctypes
    import os
    import signal

    parent = os.environ.get("MVP_STUDY_PARENT")
    if not parent or not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != int(parent):  # the study died before the signal was asked for
        sys.exit(128 + signal.SIGTERM)


def _output_to(log: str) -> None:
    """Send stdout and stderr, down to their file descriptors, to the end of `log`."""
    import os

    sys.stdout.flush()
    sys.stderr.flush()
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def main(jobs: list[list]) -> int:
    from mvp.cli import main as mvp

    for log, argvs in jobs:
        _output_to(log)
        for argv in argvs:
            print(f"$ mvp {' '.join(argv)}", flush=True)
            try:
                mvp(argv)
            except SystemExit as err:
                code = err.code if isinstance(err.code, int) else (0 if err.code is None else 1)
                if code:
                    return code
    return 0


if __name__ == "__main__":
    die_with_parent()
    sys.exit(main(json.loads(sys.argv[1])))
