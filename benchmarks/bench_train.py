"""PPO training throughput benchmark; the same as `mvp bench train` (same arguments).

python benchmarks/bench_train.py --out docs/bench_train.json
"""

from __future__ import annotations

import sys

from mvp.cli import main

if __name__ == "__main__":
    main(["bench", "train", *sys.argv[1:]])
