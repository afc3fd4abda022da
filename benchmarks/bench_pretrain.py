"""MAE pre-training throughput benchmark; the same as `mvp bench pretrain` (same arguments).

python benchmarks/bench_pretrain.py --out docs/bench_pretrain.json
"""

from __future__ import annotations

import sys

from mvp.cli import main

if __name__ == "__main__":
    main(["bench", "pretrain", *sys.argv[1:]])
