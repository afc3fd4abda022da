"""`mvp report oracle`: the oracle-state results table and figures of docs/results.md, from run
folders and the records that outlive them (encoders are ranked by `mvp study report`);
`mvp report results`: the results page's tables written from the records (mvp.study.results)."""

from __future__ import annotations

from dataclasses import dataclass

from tyro.conf import Positional

from mvp.envs.tasks import VERSION


@dataclass
class OracleReportConfig:
    """Print the markdown table of oracle-state runs and write oracle_<Task>-v<version>.png."""

    runs_dir: Positional[str]
    """Folder of run folders named <Task>[-<variant>]-state[-<variant>]-s<seed> (a study's
    runs/ folder too)."""
    fig_dir: Positional[str]
    """Where the figures go (docs/figures for the results page)."""
    records: str = ""
    """Folder of run records to write (one per run folder) and to read (those whose run
    folder is gone): the table and figures outlive the run folders."""
    version: int = VERSION
    """Task version to report; a table or figure never mixes two."""


def main_oracle(cfg: OracleReportConfig) -> None:
    from mvp.rl.report import oracle_report

    oracle_report(cfg.runs_dir, cfg.fig_dir, cfg.records or None, cfg.version)


@dataclass
class ResultsReportConfig:
    """Write the results page's tables and the numbers quoted in its prose (and in the other
    pages the manifest lists: the README) from the run records; docs/results.toml says which
    records form which table, each inline quote `<!-- q KIND ... -->` which records it reads
    (mvp.study.results); `--check` only compares."""

    manifest: str = "docs/results.toml"
    """The results manifest (TOML): the page, the other pages with quotes, the records folder,
    the tables."""
    check: bool = False
    """Write nothing; exit 1 where the page's tables (or the quoted figures) differ from what
    the records say."""


def main_results(cfg: ResultsReportConfig) -> None:
    import sys

    from mvp.study.results import write_results

    same, stale = write_results(cfg.manifest, check=cfg.check)
    if cfg.check and not same:
        print(
            f"mvp report results: the tables (and quoted figures) {', '.join(stale)} differ from "
            f"what the records say; run `mvp report results --manifest {cfg.manifest}` and "
            "commit the pages",
            file=sys.stderr,
        )
        raise SystemExit(1)
    print("up to date" if same else f"wrote the tables (and quoted figures) {', '.join(stale)}")
