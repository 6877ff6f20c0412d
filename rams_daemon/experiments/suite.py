"""The driver: the experiments in order (one module each), the header that says what they ran on,
and docs/results.md written from their template blocks (see prose.py)."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path

import psutil

from .. import __version__
from ..config import Config
from ..models import ModelLibrary
from ..pressure import PressureSampler
from . import beyond, claims, exp1, exp2, exp3, exp4, exp5, exp6, exp7, exp_loadgen, prose
from .common import Context, Result, Sizes, machine, render
from .harness import dev_config, dev_sets, find_assets
from .provenance import InForce, choose_calibration, load_average, source_commit, weights, weights_sentence

# name -> run, in the order of docs/results.md (exp5 is Exp. 5 and 10, exp7 is Exp. 7 and 8)
EXPERIMENTS: dict[str, Callable[[Context], Result]] = {
    "loadgen": exp_loadgen.run,
    "exp1": exp1.run,
    "exp2": exp2.run,
    "exp3": exp3.run,
    "exp4": exp4.run,
    "exp5": exp5.run,
    "exp6": exp6.run,
    "exp7": exp7.run,
    "beyond": beyond.run,
}


def header(
    *,
    command: str,
    seconds: float,
    load_start: str,
    load_end: str,
    commit: str,
    chosen: InForce,
    cfg: Config,
    quick: bool,
) -> str:
    """The head of results.md: what ran, on which machine and how loaded, the calibration in force and
    where it came from (stamped when ``--force`` used a busy one), and the SWAS weights."""
    cal = chosen.cal
    return prose.fill(
        "head",
        command=command or "rams-experiments",
        date=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M}",
        version=__version__,
        **machine(),
        memory=f"{psutil.virtual_memory().total / 2**30:.0f}",
        python=f"{platform.python_implementation()} {platform.python_version()}",
        seconds=f"{seconds:.0f}",
        load_start=load_start,
        load_end=load_end,
        commit=commit,
        r_idle=f"{cal.r_idle:.3f}",
        theta_low=f"{cal.theta_low:.3f}",
        theta_high=f"{cal.theta_high:.3f}",
        cpu_source=cfg.monitor.cpu_source,
        layout=cfg.inference.layout,
        calibration_source=chosen.source,
        forced=prose.fill("head.forced", reason=chosen.busy) if chosen.busy else "",
        weights=weights_sentence(weights(cfg)),
        quick=prose.fill("head.quick") if quick else "",
    )


def run_all(
    out: Path,
    quick: bool = False,
    only: Sequence[str] | None = None,
    command: str = "",
    progress: bool | None = False,
    *,
    r_idle: float | None = None,
    calibration_file: str | os.PathLike[str] | None = None,
    force: bool = False,
) -> Path:
    """Run the experiments (``only`` a subset), write ``out`` and its plots under ``out.parent/img``.

    The calibration is ``r_idle``, else ``calibration_file``, else measured now; a busy one raises
    CalibrationBusy (exit 75) before anything runs, unless ``force``. ``progress``: a tqdm bar per
    experiment on stderr (one tick per policy run); None shows it on a terminal only.
    """
    commit, load_start, t0 = source_commit(), load_average(), time.monotonic()
    assets = find_assets()
    sizes = Sizes.quick() if quick else Sizes()
    cfg = dev_config(assets)
    sampler = PressureSampler(cfg.monitor)
    chosen = choose_calibration(
        cfg, sizes.calib_n, r_idle=r_idle, path=calibration_file, force=force, sample=sampler.sample
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    img = out.parent / "img"
    img.mkdir(parents=True, exist_ok=True)
    lib = ModelLibrary.from_config(cfg)
    cal = chosen.cal
    ctx = Context(
        cfg,
        lib,
        sampler,
        cal.r_idle,
        (cal.theta_low, cal.theta_high),
        sizes,
        img,
        assets,
        plt=plt,
        overrides=tuple(dev_sets(assets)),
    )
    sections, found = [], []
    for name, run in EXPERIMENTS.items():
        if only and name not in only:
            continue
        with tqdm(desc=name, unit="run", disable=None if progress is None else not progress, leave=True) as bar:
            ctx.progress = bar
            result = run(ctx)
        ctx.progress = None
        ctx.figures.update(result.figures)
        found += result.claims
        sections.append(render(ctx, result))
    sections.append(prose.fill("exp9"))
    if found:
        sections.insert(0, prose.fill("claims", table=claims.summary_table(found)))
    head = header(
        command=command,
        seconds=time.monotonic() - t0,
        load_start=load_start,
        load_end=load_average(),
        commit=commit,
        chosen=chosen,
        cfg=cfg,
        quick=quick,
    )
    out.write_text(head + "\n\n" + "\n\n".join(sections) + "\n")
    return out
