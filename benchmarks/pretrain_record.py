"""A released encoder's pre-training record for docs/runs/pretrain/: the run's config, summary
and every metrics row, with the machine's own paths replaced by the names the release script's
usage gives them (so the record says what ran, not where).

    python benchmarks/pretrain_record.py RUN_DIR --command "bash benchmarks/release_....sh ..." \
        --path /work/shared/data/tiny-imagenet=TINY_IMAGENET --out docs/runs/pretrain/NAME.json
"""

from __future__ import annotations

import argparse
import json
import os


def _replace(value, paths: list[tuple[str, str]]):
    if isinstance(value, str):
        for path, name in paths:
            value = value.replace(path, name)
        return value
    if isinstance(value, list):
        return [_replace(v, paths) for v in value]
    if isinstance(value, dict):
        return {k: _replace(v, paths) for k, v in value.items()}
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--command", required=True, help="the command that rebuilds it")
    parser.add_argument("--path", action="append", default=[], help="PATH=NAME, e.g. a data folder")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    run = os.path.abspath(args.run_dir)
    paths = [tuple(p.split("=", 1)) for p in args.path]
    paths.append((os.path.dirname(run) + os.sep, ""))  # the run folder by its own name
    with open(os.path.join(run, "config.json")) as f:
        config = json.load(f)
    with open(os.path.join(run, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(run, "metrics.jsonl")) as f:
        metrics = [json.loads(line) for line in f if line.strip()]
    record = {
        "kind": "supervised" if config.get("labels") else "mae",
        "command": args.command,
        "config": _replace(config, paths),
        "summary": _replace(summary, paths),
        "metrics": metrics,
    }
    with open(args.out, "w") as f:
        json.dump(record, f, indent=1)
        f.write("\n")
    print(f"wrote {args.out} ({len(metrics)} metrics rows)")


if __name__ == "__main__":
    main()
