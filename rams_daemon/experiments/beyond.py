"""Beyond the paper: probes, track-held locks and the latency deadline, against the paper's policies."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field, replace
from typing import Any

from ..boxes import iou
from ..config import Config
from ..loadgen import PROFILES, LoadGenerator
from ..report.render import add_weighted_recall
from ..tracker import VruTracker
from ..vru import VRU_LABELS
from . import prose
from .common import FIXED, PAPER_POLICIES, Context, Result, f, latency, mix, percentiles
from .harness import Frame, RunResult, clip_frames, kitti_frames
from .prose import Table

VARIANTS: dict[str, tuple[str, dict]] = {  # label -> (policy, config changes)
    "safety2+probe": ("safety2", {"probe": {"enabled": True}}),
    "safety2+track": ("safety2", {"track": {"enabled": True}}),
    "safety2+deadline": ("safety2", {"deadline": {"deadline_ms": 50.0}}),
    "safety2+probe+track": ("safety2", {"probe": {"enabled": True}, "track": {"enabled": True}}),
}


def _variant_cfg(cfg: Config, changes: dict) -> Config:
    pol = cfg.policy
    for key, vals in changes.items():
        pol = replace(pol, **{key: replace(getattr(pol, key), **vals)})
    return replace(cfg, policy=pol)


def reference_tracks(steps, window_s: float = 0.5, conf: float = 0.25) -> list[list[tuple[int, tuple]]]:
    """VRU tracks from a run's detections: lists of (frame index, box)."""
    tr = VruTracker(0.3, window_s)
    tracks: dict[int, list] = {}
    for i, s in enumerate(steps):
        boxes = [d.box for d in s.detections if d.label in VRU_LABELS and d.conf >= conf]
        for track, box in zip(tr.update(boxes, s.t), boxes):
            tracks.setdefault(track.id, []).append((i, box))
    return list(tracks.values())


def blind_delays(tracks, steps, fps: float, conf: float = 0.25) -> tuple[list[float], int]:
    """Delay from each reference track's first detection to the policy's first matching one."""
    delays, missed = [], 0
    for track in tracks:
        first = track[0][0]
        hit = next(
            (
                i
                for i, box in track
                if any(d.label in VRU_LABELS and d.conf >= conf and iou(d.box, box) >= 0.5 for d in steps[i].detections)
            ),
            None,
        )
        if hit is None:
            missed += 1
        else:
            delays.append((hit - first) / fps)
    return delays, missed


def track_sentence(same: bool) -> str:
    return prose.fill("beyond.track_same" if same else "beyond.track_differs")


@dataclass
class _Synthetic:
    """The beyond-the-paper runs under synthetic pressure: table rows, Pareto points, blind-time rows."""

    rows: list = field(default_factory=list)
    pareto: dict = field(default_factory=dict)
    blind_rows: list = field(default_factory=list)
    worst_long: dict[str, float] = field(default_factory=dict)  # label -> max blind s of long tracks


def _beyond_synthetic(ctx: Context, kitti: list[Frame], clip: list[Frame]) -> _Synthetic:
    labels = list(FIXED + PAPER_POLICIES) + list(VARIANTS)
    out = _Synthetic()
    # pseudo ground truth on the clip: fixed-MEDIUM's VRU detections
    ref = ctx.run(ctx.cfg, "fixed-medium", clip, level=lambda t: 0.0)
    clip_gt = [
        Frame(
            frame.image,
            [
                {"label": "person", "box": list(d.box), "ignore": False}
                for d in s.detections
                if d.label in VRU_LABELS and d.conf >= 0.25
            ],
        )
        for frame, s in zip(clip, ref.steps)
    ]
    tracks = reference_tracks(ref.steps)
    long_tracks = [t for t in tracks if (t[-1][0] - t[0][0]) / 10.0 >= ctx.cfg.policy.probe.interval_s]
    inputs = (("KITTI slideshow", kitti, ctx.sizes.slideshow_repeat), ("demo clip", clip_gt, 1))
    for data_name, frames, repeat in inputs:
        for level in ("moderate", "heavy"):
            runs = {}
            for label in labels:
                pol, changes = VARIANTS.get(label, (label, {}))
                runs[label] = ctx.run(
                    _variant_cfg(ctx.cfg, changes),
                    pol,
                    frames,
                    level=ctx.level(PROFILES[level]),
                    repeat=repeat,
                    label=label,
                    source=data_name,
                )
            sums = []
            for run in runs.values():
                s = run.summary
                s["mean_ms"], s["p95_ms"] = latency(run)
                s["probes"] = sum(st.probe for st in run.steps)
                sums.append(s)
            add_weighted_recall(sums)
            for s in sums:
                v = s["vru"] or {}
                out.rows.append(
                    [
                        data_name,
                        level,
                        s["policy"],
                        f(s["mean_ms"]),
                        f(s["p95_ms"]),
                        mix(s),
                        f(s["weighted_recall"], 3),
                        f(v.get("recall"), 3),
                        f(v.get("frame_miss_rate"), 3),
                        s["probes"],
                    ]
                )
                out.pareto[(data_name, level, s["policy"])] = (s["mean_ms"], s["weighted_recall"])
            if data_name == "demo clip" and level == "heavy":
                for label, run in runs.items():
                    d, missed = blind_delays(tracks, run.steps, 10.0)
                    dl, ml = blind_delays(long_tracks, run.steps, 10.0)
                    out.blind_rows.append(
                        [
                            label,
                            len(tracks),
                            missed,
                            f(statistics.median(d), 2) if d else "-",
                            f(percentiles(d, 0.95)[0], 2) if d else "-",
                            f(max(d), 2) if d else "-",
                            f"{len(long_tracks) - ml}/{len(long_tracks)}",
                            f(max(dl), 2) if dl else "-",
                        ]
                    )
                    out.worst_long[label] = max(dl) if dl else float("nan")
    return out


def _beyond_live(ctx: Context, clip: list[Frame]) -> dict[str, RunResult]:
    """The deadline only matters when real load stretches latency: burst load, live monitor."""
    live = {}
    with LoadGenerator(PROFILES["burst"]):
        time.sleep(1.0)
        for label in ("fixed-medium", "safety2", "safety2+deadline", "safety2+probe"):
            pol, changes = VARIANTS.get(label, (label, {}))
            live[label] = ctx.run(
                _variant_cfg(ctx.cfg, changes), pol, clip[: ctx.sizes.deadline_frames], sampler=ctx.sampler, label=label
            )
    return live


def _live_row(label: str, run: RunResult) -> list[object]:
    mean, p95 = latency(run)
    over = sum(s.latency_ms > 50.0 for s in run.steps) / max(1, len(run.steps))
    return [label, f(mean), f(p95), f(100 * over, 0), mix(run.summary), sum(s.probe for s in run.steps)]


def _beyond_defaults(ctx: Context, syn: _Synthetic, live: dict[str, RunResult]) -> str:
    """Where the options lose (probe cost against blind time), and why the defaults are off."""
    blind = {r[0]: r for r in syn.blind_rows}
    if "safety2" not in blind or "safety2+probe" not in blind or "safety2" not in live or "safety2+probe" not in live:
        return ""
    rows = syn.rows
    track_same = all(
        r[5:9] == s[5:9] for r in rows for s in rows if r[2] == "safety2+track" and s[2] == "safety2" and r[:2] == s[:2]
    )
    (probe_mean, probe_p95), (base_mean, base_p95) = latency(live["safety2+probe"]), latency(live["safety2"])
    worst = syn.worst_long.get("safety2+probe", float("nan"))
    within = worst <= ctx.cfg.policy.probe.interval_s + 0.1 + 1e-9
    return prose.fill(
        "beyond.defaults",
        cost_mean=f"{probe_mean - base_mean:+.1f}",
        cost_p95=f"{probe_p95 - base_p95:+.1f}",
        found_without=blind["safety2"][6],
        found_with=blind["safety2+probe"][6],
        worst=blind["safety2+probe"][7],
        bound_word="within" if within else "OUTSIDE",
        track_sentence=track_sentence(track_same),
    )


def run(ctx: Context) -> Result:
    sizes = ctx.sizes
    kitti = kitti_frames(ctx.assets, sizes.kitti_frames)
    clip = clip_frames(ctx.assets, sizes.clip_frames)
    syn = _beyond_synthetic(ctx, kitti, clip)
    live = _beyond_live(ctx, clip)
    figures = {f"blind_max_long_{label}": v for label, v in syn.worst_long.items()}
    if "safety2" in live and "safety2+probe" in live:
        figures["probe_cost_mean_ms"] = latency(live["safety2+probe"])[0] - latency(live["safety2"])[0]

    def draw(plt: Any) -> Any:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, data_name in zip(axes, ("KITTI slideshow", "demo clip")):
            for (dn, level, pol), (x, y) in syn.pareto.items():
                if dn == data_name and level == "heavy" and y is not None:
                    ax.scatter(x, y, marker="s" if "+" in pol else "o")
                    ax.annotate(pol, (x, y), fontsize=6)
            ax.set_title(f"{data_name}, heavy")
            ax.set_xlabel("mean latency (ms)")
            ax.set_ylabel("weighted VRU recall")
        return fig

    return Result(
        "beyond",
        {
            "repeat": sizes.slideshow_repeat,
            "kitti_n": len(kitti),
            "clip_frames": sizes.clip_frames,
            "table": Table(
                [
                    "input",
                    "load",
                    "policy",
                    "mean ms",
                    "P95 ms",
                    "tier mix N/S/M %",
                    "weighted VRU recall",
                    "VRU recall",
                    "frame miss rate",
                    "probes",
                ],
                syn.rows,
            ),
            "blind_table": Table(
                ["policy", "tracks", "never found", "median s", "P95 s", "max s", "long tracks found", "max s (long)"],
                syn.blind_rows,
            ),
            "live_table": Table(
                ["policy", "mean ms", "P95 ms", "% frames over 50 ms", "tier mix N/S/M %", "probes"],
                [_live_row(label, run) for label, run in live.items()],
            ),
            "defaults": _beyond_defaults(ctx, syn, live),
        },
        figures=figures,
        plots={"plot": ("beyond_pareto.png", draw)},
    )
