from __future__ import annotations

import json
import pathlib

import pytest

from mvp.rl.plots import plot_panels, plot_success
from mvp.rl.records import read_metrics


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


def test_success_plot_draws_the_criteria_every_row_logs(tmp_path) -> None:
    def run(name: str, criteria: dict[str, float], partial: bool = False) -> str:
        path = tmp_path / name
        path.mkdir()
        rows = [{"env_steps": 10 * i, "success_rate": 0.1 * i, **criteria} for i in range(5)]
        if partial:  # a run logged before the criterion existed, then resumed
            del rows[0]["criterion/held"]
        (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return str(path)

    runs = [
        ("held run", run("a", {"criterion/held": 0.2, "criterion/opened": 0.5})),
        ("old run", run("b", {})),
        ("resumed", run("c", {"criterion/held": 0.1}, partial=True)),
    ]
    out = tmp_path / "success.png"
    labels = plot_success(runs, str(out), title="KukaPick")
    assert labels == ["held run", "held run: held", "held run: opened", "old run", "resumed"]
    assert plot_panels([("t", runs[:1])], str(out), key="criterion/held") == [["held run"]]
    # Rows already read draw as their folder does.
    read = [(label, read_metrics(path)) for label, path in runs]
    assert plot_success(read, str(out), title="KukaPick") == labels
    assert plot_success([(a, pathlib.Path(b)) for a, b in runs], str(out)) == labels


def test_the_legend_names_each_run_once_and_each_criterion_style_once(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mvp.rl.plots import _colours, _draw

    runs = []
    for name in ("a", "b"):
        path = tmp_path / name
        path.mkdir()
        rows = [
            {"env_steps": i, "success_rate": 0.1, "criterion/held": 0.1, "criterion/once": 0.2}
            for i in range(3)
        ]
        (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        runs.append((name, str(path)))
    fig, ax = plt.subplots()
    labels = _draw(ax, runs, "success_rate", "t", _colours(["a", "b"]))
    assert labels == ["a", "a: held", "a: once", "b", "b: held", "b: once"]
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["a", "b", "held", "once"]
    styles = [h.get_linestyle() for h in legend.legend_handles]
    assert styles[0] == styles[1] == "-" and len(set(styles[2:])) == 2 and "-" not in styles[2:]
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert lines["a: held"].get_linestyle() == lines["b: held"].get_linestyle() == styles[2]
    assert lines["a: once"].get_color() == lines["a"].get_color() != lines["b"].get_color()
    plt.close(fig)


def test_more_than_ten_runs_get_twenty_distinct_colours(tmp_path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mvp.rl.plots import _colours, _draw

    runs = []
    for i in range(12):
        path = tmp_path / f"r{i}"
        path.mkdir()
        (path / "metrics.jsonl").write_text(json.dumps({"env_steps": 1, "success_rate": 0.5}))
        runs.append((f"r{i}", str(path)))
    fig, ax = plt.subplots()
    _draw(ax, runs, "success_rate", "t", _colours([label for label, _ in runs]))
    assert len({line.get_color() for line in ax.get_lines()}) == 12
    plt.close(fig)


def test_a_label_has_one_colour_in_every_panel(tmp_path, monkeypatch) -> None:
    """A study's figure: an encoder missing from one task's panel does not shift the colours
    of the others there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [{"env_steps": i, "success_rate": 0.1} for i in range(3)]
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)
    panels = [("FrankaReach", [("mae", rows), ("random", rows)]), ("KukaReach", [("random", rows)])]
    plot_panels(panels, str(tmp_path / "fig.png"))
    franka, kuka = figures[0].axes
    colour = {line.get_label(): line.get_color() for line in franka.get_lines()}
    assert colour["mae"] != colour["random"] == kuka.get_lines()[0].get_color()
    monkeypatch.undo()
    plt.close(figures[0])


def test_a_figure_never_mixes_task_versions(tmp_path) -> None:
    rows = [{"env_steps": 10 * i, "success_rate": 0.1 * i} for i in range(3)]
    for name, config in (("old", {}), ("v0", {"task_version": 0}), ("v1", {"task_version": 1})):
        run = tmp_path / name
        run.mkdir()
        (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (run / "config.json").write_text(json.dumps({"task": "FrankaReach", **config}))
    out = str(tmp_path / "fig.png")
    plot_success([("a", str(tmp_path / "v0")), ("b", str(tmp_path / "v0"))], out)
    with pytest.raises(ValueError, match="names no task version"):  # an earlier mvp's run
        plot_success([("a", str(tmp_path / "old"))], out)
    with pytest.raises(ValueError, match=r"never mixes task versions: .*v0 \(v0\), .*v1 \(v1\)"):
        plot_panels(
            [("x", [("a", str(tmp_path / "v0"))]), ("y", [("b", str(tmp_path / "v1"))])], out
        )
