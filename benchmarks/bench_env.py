"""Env throughput benchmark; the same as `mvp bench env` (arguments are the same too).

python benchmarks/bench_env.py --tasks all --out docs/bench_env.json
"""

from __future__ import annotations

import sys

from mvp.cli import main

if __name__ == "__main__":
    main(["bench", "env", *sys.argv[1:]])
