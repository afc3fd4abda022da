"""Does a pixel policy depend on the precision its features were computed in? Evaluates a PPO
run's last checkpoint with its frozen encoder's features in another precision than it trained
with (fp32 <-> bf16), on the same evaluation episodes as `mvp eval`: if the success moves beyond
its interval, the policy reads feature details that rounding changes.

The run folder is copied (its checkpoint's config says the other `encoder_dtype`), evaluated
there by `mvp eval`, and the two evaluations printed side by side; the run is not changed.

    python diagnostics/cross_precision.py RUN [--dtype fp32|bf16] [--episodes 200]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run")
    p.add_argument("--dtype", default="", help="precision to evaluate in (default: the other)")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--out", default="", help="write the comparison here (JSON)")
    args = p.parse_args()
    from mvp.cli import main as mvp
    from mvp.runs.checkpoint import load_checkpoint, save_checkpoint

    ckpt = load_checkpoint(os.path.join(args.run, "checkpoint.pt"), "ppo")
    with open(os.path.join(args.run, "summary.json")) as f:
        trained = json.load(f).get("encoder_precision")
    other = args.dtype or {"fp32": "bf16", "bf16": "fp32"}[trained]
    with tempfile.TemporaryDirectory() as tmp:
        copy = os.path.join(tmp, os.path.basename(os.path.normpath(args.run)))
        os.makedirs(copy)
        for name in ("config.json", "summary.json"):
            shutil.copy(os.path.join(args.run, name), copy)
        ckpt["config"]["encoder_dtype"] = other
        payload = {k: v for k, v in ckpt.items() if k != "kind"}
        save_checkpoint(os.path.join(copy, "checkpoint.pt"), payload, "ppo")
        mvp(["eval", "--run", copy, "--episodes", str(args.episodes), "--video-episodes", "0"])
        with open(os.path.join(copy, "eval.json")) as f:
            crossed = json.load(f)
    own_path = os.path.join(args.run, "eval.json")
    own = json.load(open(own_path)) if os.path.exists(own_path) else None  # noqa: SIM115
    rows = {"trained_in": trained, "evaluated_in": other, "crossed": crossed, "own": own}
    for label, ev in (("own " + str(trained), own), ("crossed " + other, crossed)):
        if ev:
            lo, hi = ev["success_ci95"]
            print(f"{label}: success {ev['success_rate']:.3f} ({lo:.3f}-{hi:.3f}), "
                  f"precision {ev.get('machine', {}).get('encoder_precision')}")  # fmt: skip
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
