"""Offline report: matching, recall, SWAS, tables and plots over RAMS recordings."""

from .metrics import swas, swas_normalised, wilson
from .runs import FileReport, RunStats, read_runs

__all__ = ["FileReport", "RunStats", "read_runs", "swas", "swas_normalised", "wilson", "build_report", "summarise"]


def summarise(runs: dict, files: list) -> tuple[list[dict], list[dict], list[RunStats]]:
    """(summaries, file reports, run objects) of accumulated runs, however they were read."""
    from dataclasses import asdict

    from .render import add_weighted_recall

    run_list = list(runs.values())
    summaries = [r.summary() for r in run_list]
    add_weighted_recall(summaries)
    return summaries, [dict(asdict(f), path=str(f.path)) for f in files], run_list


def build_report(paths, beta: float = 2.0, accuracy=None):
    """(summaries, file reports, run objects) for the given recordings, read in this process
    (on a Dask cluster: rams_daemon.fleet.distributed.build_report_on, the same figures)."""
    runs, files = read_runs(paths, beta, accuracy)
    return summarise(runs, files)
