"""Frozen-encoder throughput benchmark; the same as `mvp bench encoder` (same arguments).

python benchmarks/bench_encoder.py --out docs/bench_encoder.json
"""

from __future__ import annotations

import sys

from mvp.cli import main

if __name__ == "__main__":
    main(["bench", "encoder", *sys.argv[1:]])
