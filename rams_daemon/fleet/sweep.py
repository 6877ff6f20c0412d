"""Counterfactual policy sweeps over a detection cache.

The real controller, policies and guards run frame by frame; the chosen tier's
cached detections and latency stand in for inference, and the report's own
accumulator (:class:`~rams_daemon.report.runs.RunStats`) scores the run from
the same message layout the recorder writes. So a sweep row equals the
report of a full replay of the same input, policy, parameters and pressure,
at the cost of the controller alone.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

from .. import calibration as calib
from ..config import NO_CONFIG_FILE, Config, load_config
from ..controller import StepResult
from ..errors import ConfigError
from ..pipeline import BaseSink, FrameClock, PipelineFrame, build_controller, run_frames
from ..recording import messages
from ..replay.pressure import TracePressure, make_pressure
from ..report.render import json_safe
from ..report.runs import RunStats, frame_matches
from ..tiers import Tier
from .cache import DetectionCache


@dataclass(frozen=True)
class SweepPoint:
    """One configuration of a sweep: a policy, its grid overrides and a pressure spec."""

    policy: str
    params: tuple[str, ...]  # --set overrides of this grid point, "key=value"
    pressure: str

    @property
    def params_text(self) -> str:
        return " ".join(self.params) or "-"


def parse_grid(items: Sequence[str]) -> list[tuple[str, ...]]:
    """``key=v1,v2`` items into the cartesian product of ``key=value`` overrides.

    Values are TOML values as ``--set`` takes them, split on commas (a grid of
    strings that contain commas is not supported).
    """
    axes = []
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise ConfigError("--grid", [f"{item!r}: expected key=value1,value2,..."])
        axes.append([f"{key.strip()}={v.strip()}" for v in values.split(",") if v.strip()])
    return [tuple(p) for p in itertools.product(*axes)] if axes else [()]


def points(policies: Sequence[str], grid: Sequence[tuple[str, ...]], pressures: Sequence[str]) -> list[SweepPoint]:
    return [SweepPoint(pol, params, pres) for pol in policies for params in grid for pres in pressures]


class SweepMemo:
    """What configurations of one sweep share, built once: configs per parameter set, a
    ``trace:`` file's samples, and each frame's ground-truth matching per tier and VRU floor."""

    def __init__(self, r_idle: float):
        self.r_idle = r_idle
        self._traces: dict[str, TracePressure] = {}
        self._configs: dict[tuple, Config] = {}
        self._matches: dict[tuple, tuple] = {}

    def pressure(self, spec: str, w_c: float, clock: FrameClock):
        """A fresh pressure source for one configuration, read at ``clock``."""
        if spec.startswith("trace:"):
            if spec not in self._traces:
                # a trace: spec always makes a TracePressure
                self._traces[spec] = cast(TracePressure, make_pressure(spec, self.r_idle, w_c, clock=clock))
            trace = copy.copy(self._traces[spec])  # the samples are shared; only the clock is its own
            trace.clock = clock
            return trace
        return make_pressure(spec, self.r_idle, w_c, clock=clock)

    def config(self, path: str | None, overrides: tuple[str, ...]) -> Config:
        key = (path, overrides)
        if key not in self._configs:
            self._configs[key] = load_config(path or NO_CONFIG_FILE, overrides)
        return self._configs[key]

    def matches(self, i: int, frame, tier, vru_conf: float) -> tuple | None:
        if frame.gt is None:
            return None
        key = (i, tier, vru_conf)
        m = self._matches.get(key)
        if m is None:
            m = self._matches[key] = frame_matches(frame.gt, frame.detections[tier], vru_conf)
        return m


def calibration_for(source, r_idle: float, cfg: Config) -> calib.Calibration:
    """The thresholds a replay uses: the trace's recorded calibration, else r_idle + deltas."""
    recorded = source.calibration if isinstance(source, TracePressure) else None
    if recorded:
        return calib.Calibration.from_dict({k: v for k, v in recorded.items() if k != "schema_version"})
    lo, hi = calib.thresholds(r_idle, cfg.calibration.delta_low, cfg.calibration.delta_high)
    return calib.Calibration(r_idle, lo, hi, 0, 0.0, r_idle, r_idle, "replay", 0.0, (), "replay")


@dataclass
class PointResult:
    point: SweepPoint
    stats: RunStats
    tiers: str  # one letter per frame (N/S/M): the tier the controller chose
    seconds: float


class ScoringSink(BaseSink):
    """The report's accumulator fed each step as a recording would hold it: the codec's
    /rams/inference message, with the cache's detections of the tier that ran."""

    def __init__(self, stats: RunStats, cache: DetectionCache, memo: SweepMemo, vru_conf: float):
        self.stats, self.frames, self.memo, self.vru_conf = stats, cache.frames, memo, vru_conf
        self.letters: list[str] = []  # one per frame (N/S/M): the tier the controller chose

    def on_step(self, step: StepResult, frame: PipelineFrame) -> None:
        i = frame.image
        f = self.frames[i]
        tier = step.tier
        msg = messages.inference(
            step, source="", capture_ns=frame.capture_ns, inference_ns=frame.capture_ns, detections=f.detections[tier]
        )
        self.stats.add(cast(dict, msg), f.gt, self.memo.matches(i, f, tier, self.vru_conf))
        self.letters.append(tier.name[0])


def run_point(
    cache: DetectionCache,
    point: SweepPoint,
    *,
    config: str | None = None,
    overrides: Sequence[str] = (),
    r_idle: float = 0.05,
    beta: float = 2.0,
    memo: SweepMemo | None = None,
) -> PointResult:
    """Replay the controller over the cache for one configuration and score it."""
    t0 = time.perf_counter()
    memo = memo or SweepMemo(r_idle)
    cfg = memo.config(config, (*overrides, *point.params))
    clock = FrameClock()
    source = memo.pressure(point.pressure, cfg.monitor.w_c, clock)
    cal = calibration_for(source, r_idle, cfg)
    frames = cache.frames
    ctl = build_controller(cfg, cal, lambda tier, i: frames[i].results[tier], source, clock=clock, policy=point.policy)
    accuracy = {t.name: getattr(cfg.models, t.key).accuracy for t in Tier}
    vru_conf = cfg.policy.vru_conf
    stats = RunStats(
        ctl.policy.name,
        cache.header.get("input", ""),
        accuracy,
        beta,
        vru_conf,
        run={"pressure": point.pressure, "params": list(point.params)},
    )
    scoring = ScoringSink(stats, cache, memo, vru_conf)
    feed = (PipelineFrame(i, f.t, f.seq, int(f.t * 1e9), frame_size=f.frame_size) for i, f in enumerate(frames))
    run_frames(clock.follow(feed), ctl, [scoring])  # the one frame loop; a frame's "image" is its index
    stats.label = f"{ctl.policy.name} {point.params_text} @ {point.pressure}"
    return PointResult(point, stats, "".join(scoring.letters), time.perf_counter() - t0)


def run_sweep(cache: DetectionCache, pts: Iterable[SweepPoint], **kw) -> Iterator[PointResult]:
    """Every point in-process, in order (the Dask path in distributed.py runs the same run_point)."""
    memo = kw.pop("memo", None) or SweepMemo(kw.get("r_idle", 0.05))
    for p in pts:
        yield run_point(cache, p, memo=memo, **kw)


# ---------------------------------------------------------------- output

ROW_COLUMNS = [
    "policy",
    "params",
    "pressure",
    "N",
    "swas",
    "swas_normalised",
    "swas_star",
    "swas_star_normalised",
    "vru_recall",
    "vru_recall_lo",
    "vru_recall_hi",
    "frame_miss",
    "share_nano",
    "share_small",
    "share_medium",
    "latency_mean_ms",
    "latency_p95_ms",
    "switches",
    "stalls",
]


def row(res: PointResult) -> dict:
    """The sweep's row for one configuration: the report's metrics, flat."""
    s = res.stats.summary()
    vru = s["vru"] or {}
    lo, hi = vru.get("recall_ci95", [math.nan, math.nan])
    return {
        "policy": s["policy"],
        "params": res.point.params_text,
        "pressure": res.point.pressure,
        "N": s["N"],
        "swas": s["swas"],
        "swas_normalised": s["swas_normalised"],
        "swas_star": s["swas_oracle"],
        "swas_star_normalised": s["swas_oracle_normalised"],
        "vru_recall": vru.get("recall", math.nan),
        "vru_recall_lo": lo,
        "vru_recall_hi": hi,
        "frame_miss": vru.get("frame_miss_rate", math.nan),
        **{f"share_{t.key}": s["tier_share"].get(t.name, 0.0) for t in Tier},
        "latency_mean_ms": s["latency_ms"]["mean"],
        "latency_p95_ms": s["latency_ms"]["p95"],
        "switches": s["switches"],
        "stalls": s["stalls"],
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def to_markdown(rows: list[dict]) -> str:
    cols = [
        "policy",
        "params",
        "pressure",
        "N",
        "SWAS",
        "SWAS*",
        "VRU recall [95% CI]",
        "frame miss",
        "N/S/M %",
        "lat mean",
        "lat P95",
        "switches",
        "stalls",
    ]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        ci = f"{_fmt(r['vru_recall'])} [{_fmt(r['vru_recall_lo'])}, {_fmt(r['vru_recall_hi'])}]"
        mix = " / ".join(f"{100 * r[f'share_{t.key}']:.0f}" for t in Tier)
        out.append(
            "| "
            + " | ".join(
                [
                    r["policy"],
                    r["params"],
                    r["pressure"],
                    str(r["N"]),
                    _fmt(r["swas"]),
                    _fmt(r["swas_star"]),
                    ci,
                    _fmt(r["frame_miss"]),
                    mix,
                    f"{r['latency_mean_ms']:.1f}",
                    f"{r['latency_p95_ms']:.1f}",
                    str(r["switches"]),
                    str(r["stalls"]),
                ]
            )
            + " |"
        )
    return "\n".join(out) + "\n"


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, ROW_COLUMNS)
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def to_json(rows: list[dict]) -> str:
    return json.dumps(json_safe({"rows": rows}), indent=2)


def pareto(rows: list[dict], x: str = "latency_mean_ms", y: str = "swas_star") -> list[int]:
    """Indices of the rows no other row beats (lower ``x`` and higher ``y``, one strictly)."""
    keep = []
    for i, r in enumerate(rows):
        if math.isnan(r[y]):
            continue
        if not any(
            o is not r and not math.isnan(o[y]) and o[x] <= r[x] and o[y] >= r[y] and (o[x] < r[x] or o[y] > r[y])
            for o in rows
        ):
            keep.append(i)
    return keep


def write_pareto_plot(rows: list[dict], path: Path, y: str = "swas_star") -> Path:
    """Mean latency against SWAS* (or another column) per configuration; the front joined."""
    from ..report.plots import pyplot

    plt = pyplot()
    if all(math.isnan(r[y]) for r in rows):  # no ground truth: SWAS from detections
        y = "swas"
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for pol in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == pol]
        ax.scatter([r["latency_mean_ms"] for r in mine], [r[y] for r in mine], s=18, label=pol)
    front = sorted((rows[i] for i in pareto(rows, y=y)), key=lambda r: r["latency_mean_ms"])
    ax.plot([r["latency_mean_ms"] for r in front], [r[y] for r in front], "k--", lw=0.8, label="Pareto front")
    ax.set_xlabel("mean latency (ms, cached per-tier latencies)")
    ax.set_ylabel(y.replace("_", " "))
    ax.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def sweep_rows(results: Iterable[PointResult], on_row: Callable[[dict], None] | None = None) -> list[dict]:
    rows = []
    for res in results:
        r = row(res)
        rows.append(r)
        if on_row is not None:
            on_row(r)
    return rows
