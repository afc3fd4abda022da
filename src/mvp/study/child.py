"""`python -m mvp.study.child '[["train", ...], ["eval", ...]]'`: run `mvp` commands one after
the other in one process (a study's run: one interpreter start instead of one per command);
exits with the first failing command's status."""

from __future__ import annotations

import json
import sys


def main(argvs: list[list[str]]) -> int:
    from mvp.cli import main as mvp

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
    sys.exit(main(json.loads(sys.argv[1])))
