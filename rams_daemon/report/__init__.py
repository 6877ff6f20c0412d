"""Offline report: matching, recall, SWAS, tables and plots over RAMS recordings."""

from .metrics import swas, swas_normalised, wilson
from .runs import FileReport, RunStats, read_runs

__all__ = ["FileReport", "RunStats", "read_runs", "swas", "swas_normalised", "wilson", "build_report"]


def build_report(paths, beta: float = 2.0, accuracy=None, scheduler=None):
    """(summaries, file reports, run objects) for the given recordings.

    ``scheduler`` (``local:N`` or a Dask address) reads the files as Dask tasks
    and merges their partials (rams_daemon/fleet/distributed.py); the figures are the same.
    """
    from dataclasses import asdict

    from .render import add_weighted_recall

    if scheduler:
        from ..fleet.distributed import fleet_report

        fleet = fleet_report(list(paths), beta, accuracy, scheduler)
        runs, files = fleet.runs, fleet.files
    else:
        runs, files = read_runs(paths, beta, accuracy)
    run_list = list(runs.values())
    summaries = [r.summary() for r in run_list]
    add_weighted_recall(summaries)
    return summaries, [dict(asdict(f), path=str(f.path)) for f in files], run_list
