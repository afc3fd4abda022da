from __future__ import annotations

import json

from mvp.rl.plots import plot_panels, plot_success, read_metrics


def test_plot_success_from_metrics(tmp_path) -> None:
    for seed in (0, 1):
        run = tmp_path / f"run{seed}"
        run.mkdir()
        rows = [
            {
                "env_steps": 1000 * i,
                "success_rate": min(1.0, 0.1 * i + 0.05 * seed),
                "episode_return": 10.0 * i,
            }
            for i in range(1, 11)
        ]
        (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert len(read_metrics(str(tmp_path / "run0"))) == 10
    out = tmp_path / "fig" / "success.png"
    plot_success(
        [("mae", str(tmp_path / "run0")), ("mae", str(tmp_path / "run1"))],
        str(out),
        title="FrankaReach",
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs = [("mae", str(tmp_path / "run0")), ("random", str(tmp_path / "run1"))]
    plot_panels([("FrankaReach", runs), ("KukaReach", runs)], str(out), key="episode_return")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
