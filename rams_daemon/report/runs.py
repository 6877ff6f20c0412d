"""Stream RAMS recordings into per-run statistics.

A run is what one daemon or replay invocation recorded: files whose
``/rams/config`` carries the same run id (rotation) are merged, files with
different ids never are. Older files without a run id are keyed by
(policy, source), as before run ids existed.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from itertools import compress, repeat
from operator import add, itemgetter, mul
from pathlib import Path

from ..config import ModelsConfig, PolicyConfig
from ..recording import messages
from ..recording.damage import Damage
from ..recording.read import RecordingReader, collector_paused, reported_decoder
from ..tiers import Tier
from ..vru import CLASS_DETS, is_vru_gt
from .matching import FrameMatch, frame_match, tally
from .metrics import DetectionCounts, Histogram
from .partials import ExactMoments, Segments, Series

# The configuration's own defaults, for recordings whose /rams/config lacks a tier's accuracy.
DEFAULT_ACCURACY = {t.name: getattr(ModelsConfig(), t.key).accuracy for t in Tier}
DEFAULT_VRU_CONF = PolicyConfig().vru_conf
SERIES_POINTS = 2000  # kept for R(t)/tier plots, decimated by doubling the stride


TOPICS = frozenset(
    {messages.INFERENCE, messages.GROUND_TRUTH, messages.CONFIG, messages.EVENTS, messages.CALIBRATION}
)  # what it reads
BATCH = 4096  # frames scored together (bounded, so memory does not grow with the file)
_COLUMNS = itemgetter("tier", "latency_ms", "capture_time", "stalled", "vru")  # of a batch's messages, in C
_PRE, _INFER, _POST = itemgetter("pre"), itemgetter("infer"), itemgetter("post")
_SEC, _NSEC = itemgetter("sec"), itemgetter("nsec")


@dataclass
class FileReport:
    path: Path
    messages: int = 0
    truncated: str | None = None  # the file ends before its footer: why
    skipped: int = 0  # records whose fields read do not match the layout (the codec's checks), first reason below
    skipped_first: str | None = None
    damaged_chunks: int = 0  # chunks skipped because they do not verify (their messages are not counted)
    damage: list[str] = field(default_factory=list)  # each damaged place, by byte offset

    def skip(self, reason: str) -> None:
        self.skipped += 1
        if self.skipped_first is None:
            self.skipped_first = reason

    def damaged(self, damage: list[Damage]) -> None:
        self.damaged_chunks = sum(d.chunk for d in damage)
        self.damage = [str(d) for d in damage]


def frame_matches(gt: list[dict], dets: list[dict], vru_conf: float) -> tuple[FrameMatch, dict[str, FrameMatch]]:
    """A frame's VRU match and per-class matches (for AP): what RunStats adds per labelled frame."""
    return frame_match(gt, dets, vru_conf)


@dataclass
class RunStats:
    """One run's statistics as a mergeable partial state (see partials.py).

    Everything is a count, an exact integer sum or an order-free structure, so
    ``merge`` is associative and commutative: per-file partials merged in any
    grouping give exactly what one pass over all files gives. SWAS sums are
    kept as frame counts per (tier, VRU) and weighted by the tier's accuracy
    only in :meth:`summary`.
    """

    policy: str
    source: str
    accuracy: dict[str, float]
    beta: float
    vru_conf: float = DEFAULT_VRU_CONF
    run: dict = field(default_factory=dict)  # the header's run description ({} for older files)
    label: str = ""  # what tells this run from the others in the report (see label_runs)
    n: int = 0
    tiers: Counter = field(default_factory=Counter)
    latency: ExactMoments = field(default_factory=ExactMoments)
    latency_hist: Histogram = field(default_factory=Histogram)
    tier_latency: dict[str, ExactMoments] = field(default_factory=dict)
    stalls: int = 0
    dropped: int = 0
    segments: Segments = field(default_factory=Segments)  # tier switches, also across pieces
    by_vru: Counter = field(default_factory=Counter)  # (tier, detected VRU) -> frames
    by_gt_vru: Counter = field(default_factory=Counter)  # (tier, ground-truth VRU) -> frames with labels
    gt_n: int = 0  # inference frames that carry ground truth
    all_det: DetectionCounts = field(default_factory=DetectionCounts)
    per_tier: dict[str, DetectionCounts] = field(default_factory=dict)
    plot: Series = field(default_factory=lambda: Series(SERIES_POINTS))
    first_ns: int | None = None  # earliest and latest capture time seen (min/max merge)
    last_ns: int | None = None
    thresholds: tuple[float, float] | None = None  # (theta_low, theta_high) in force, from /rams/calibration

    def add(
        self, msg: dict, gt: list[dict] | None, matches: tuple[FrameMatch, dict[str, FrameMatch]] | None = None
    ) -> None:
        """One /rams/inference message and its ground truth; ``matches``: the frame's
        :func:`frame_matches` when the caller has them already (a sweep reuses them)."""
        tier = msg["tier"]
        v = bool(msg.get("vru"))
        self.n += 1
        self.tiers[tier] += 1
        lat = msg.get("latency_ms") or {}
        total = float(lat.get("pre", 0.0)) + float(lat.get("infer", 0.0)) + float(lat.get("post", 0.0))
        self.latency.add(total)
        self.latency_hist.add(total)
        tl = self.tier_latency.get(tier)
        if tl is None:
            tl = self.tier_latency[tier] = ExactMoments()
        tl.add(total)
        self.segments.add(tier)
        self.stalls += bool(msg.get("stalled"))
        self.by_vru[tier, v] += 1
        t = msg.get("capture_time")
        ns = messages.ns_of(t) if t else 0
        self.plot.add(ns, msg.get("R"), tier)
        if self.first_ns is None or ns < self.first_ns:
            self.first_ns = ns
        if self.last_ns is None or ns > self.last_ns:
            self.last_ns = ns
        if gt is None:
            return
        self.gt_n += 1
        v_star = any(is_vru_gt(o["label"], o.get("ignore", False)) for o in gt)
        self.by_gt_vru[tier, v_star] += 1
        self.add_matches(tier, v_star, *(matches or frame_matches(gt, msg.get("detections", []), self.vru_conf)))

    def add_frames(self, msgs: list[dict], gts: list[list[dict] | None]) -> None:
        """What :meth:`add` does for each message and its ground truth, in order, for messages
        the report's decoders gave (messages.reported_decoder: every field there but ``R``).

        A batch is taken in passes over its columns that run mostly in C, and its labelled
        frames are matched per tier by :func:`~.matching.tally`; the counts and exact sums
        come out the same as frame by frame."""
        tiers, lats, times, stalled, vru = zip(*map(_COLUMNS, msgs))
        # (pre + infer) + post and sec * 10**9 + nsec, as add computes them, mapped in C
        totals = list(map(add, map(add, map(_PRE, lats), map(_INFER, lats)), map(_POST, lats)))
        ns = list(map(add, map(mul, map(_SEC, times), repeat(1_000_000_000)), map(_NSEC, times)))
        self.n += len(msgs)
        self.tiers.update(tiers)
        self.latency_hist.add_many(totals)
        for tier in dict.fromkeys(tiers):
            tl = self.tier_latency.get(tier)
            if tl is None:
                tl = self.tier_latency[tier] = ExactMoments()
            part = ExactMoments()  # the tier's sums, added to the run's too: exact integers, the same either way
            part.add_many(list(compress(totals, map(tier.__eq__, tiers))))
            tl.merge(part)
            self.latency.merge(part)
        self.segments.add_many(tiers)
        self.stalls += stalled.count(True)
        self.by_vru.update(zip(tiers, vru))
        self.plot.add_many(zip(ns, map(dict.get, msgs, repeat("R")), tiers))
        lo, hi = min(ns), max(ns)
        if self.first_ns is None or lo < self.first_ns:
            self.first_ns = lo
        if self.last_ns is None or hi > self.last_ns:
            self.last_ns = hi
        labelled: dict[str, list] = {}
        for m, gt, tier in zip(msgs, gts, tiers):
            if gt is not None:
                labelled.setdefault(tier, []).append((m["detections"], gt))
        for tier, frames in labelled.items():
            t = tally(frames, self.vru_conf)
            self.gt_n += t.frames
            # a frame has a ground-truth VRU when the class-agnostic matching had objects to find
            for v_star, count in ((True, t.gt_frames), (False, t.frames - t.gt_frames)):
                if count:
                    self.by_gt_vru[tier, v_star] += count
            tier_counts = self.per_tier.get(tier)
            if tier_counts is None:
                tier_counts = self.per_tier[tier] = DetectionCounts()
            for counts in (self.all_det, tier_counts):
                counts.tp += t.tp
                counts.fp += t.fp
                counts.fn += t.fn
                counts.gt_frames += t.gt_frames
                counts.missed_frames += t.missed
                for cls, scored, npos in zip(CLASS_DETS, t.scored, t.npos):
                    counts.ap[cls].add(scored, npos)

    def add_matches(self, tier: str, v_star: bool, m: FrameMatch, by_class: dict[str, FrameMatch]) -> None:
        tier_counts = self.per_tier.get(tier)
        if tier_counts is None:
            tier_counts = self.per_tier[tier] = DetectionCounts()
        for counts in (self.all_det, tier_counts):
            counts.tp += m.tp
            counts.fp += m.fp
            counts.fn += m.fn
            if v_star:
                counts.gt_frames += 1
                counts.missed_frames += m.tp == 0
            for cls, cm in by_class.items():
                counts.ap[cls].add(cm.scored, cm.tp + cm.fn)

    def merge(self, other: RunStats) -> RunStats:
        """Add ``other``'s partial state (another piece of the same run) into this one."""
        if (self.policy, self.source, self.beta, self.vru_conf, self.accuracy) != (
            other.policy,
            other.source,
            other.beta,
            other.vru_conf,
            other.accuracy,
        ):
            raise ValueError(f"cannot merge runs {self.policy}@{self.source} and {other.policy}@{other.source}")
        if other.segments.pieces and (
            not self.segments.pieces or min(other.segments.pieces) < min(self.segments.pieces)
        ):
            self.run = other.run  # the earliest piece's header describes the run
            self.thresholds = other.thresholds or self.thresholds
        self.n += other.n
        self.tiers.update(other.tiers)
        self.latency.merge(other.latency)
        self.latency_hist.merge(other.latency_hist)
        for tier, m in other.tier_latency.items():
            self.tier_latency.setdefault(tier, ExactMoments()).merge(m)
        self.stalls += other.stalls
        self.dropped += other.dropped
        self.segments.merge(other.segments)
        self.by_vru.update(other.by_vru)
        self.by_gt_vru.update(other.by_gt_vru)
        self.gt_n += other.gt_n
        self.all_det.merge(other.all_det)
        for tier, c in other.per_tier.items():
            self.per_tier.setdefault(tier, DetectionCounts()).merge(c)
        self.plot.merge(other.plot)
        if self.thresholds is None:
            self.thresholds = other.thresholds
        if other.first_ns is not None and other.last_ns is not None:  # both set by the same frame
            self.first_ns = other.first_ns if self.first_ns is None else min(self.first_ns, other.first_ns)
            self.last_ns = other.last_ns if self.last_ns is None else max(self.last_ns, other.last_ns)
        return self

    @property
    def switches(self) -> int:
        return self.segments.switches

    @property
    def series(self) -> list[tuple[float, float | None, str]]:
        """(capture s, R, tier), at most SERIES_POINTS of them, for the R(t)/tier plots."""
        return self.plot.points()

    def _acc(self, tier: str) -> float:
        return self.accuracy.get(tier, DEFAULT_ACCURACY.get(tier, 0.0))

    def _weighted(self, counts: Counter) -> tuple[float, float]:
        """(sum a_i (1 + beta v_i), sum (1 + beta v_i)) over the frames counted by (tier, v)."""
        num = den = 0.0
        for (tier, v), c in sorted(counts.items()):
            w = c * (1 + self.beta * v)
            num += self._acc(tier) * w
            den += w
        return num, den

    def summary(self) -> dict:
        n = self.n
        nan = float("nan")
        shares = {t.name: self.tiers.get(t.name, 0) / n for t in Tier} if n else {}
        swas_num, swas_den = self._weighted(self.by_vru)
        oracle_num, oracle_den = self._weighted(self.by_gt_vru)
        acc_sum = sum(self._acc(t) * c for t, c in sorted(self.tiers.items()))
        switches = self.switches
        return {
            "policy": self.policy,
            "source": self.source,
            "N": n,
            "run_id": self.run.get("id"),
            "pressure": self.run.get("pressure"),
            "label": self.label or _fallback_label(self.policy, self.source),
            "tier_share": shares,
            "latency_ms": {
                "mean": self.latency.mean if n else nan,
                "sd": self.latency.sd,
                "p50": self.latency_hist.percentile(0.50),
                "p95": self.latency_hist.percentile(0.95),
                "p99": self.latency_hist.percentile(0.99),
            },
            "tier_latency_ms": {
                t: m.mean for t, m in sorted(self.tier_latency.items(), key=lambda kv: _tier_rank(kv[0]))
            },
            "switches": switches,
            "switches_per_inference": switches / n if n else nan,
            "stalls": self.stalls,
            "dropped": self.dropped,
            "beta": self.beta,
            "a_bar": acc_sum / n if n else nan,
            "swas": swas_num / (n * (1 + self.beta)) if n else nan,
            "swas_normalised": swas_num / swas_den if n else nan,
            "gt_frames": self.gt_n,
            "swas_oracle": oracle_num / (self.gt_n * (1 + self.beta)) if self.gt_n else nan,
            "swas_oracle_normalised": oracle_num / oracle_den if self.gt_n else nan,
            "vru": self.all_det.summary() if self.gt_n else None,
            "per_tier": {t: c.summary() for t, c in sorted(self.per_tier.items(), key=lambda kv: _tier_rank(kv[0]))},
        }


def _tier_rank(tier: str) -> tuple:
    return (Tier[tier].value, "") if tier in Tier.__members__ else (len(Tier), tier)


def _accuracies(config: dict) -> dict[str, float]:
    models = config.get("models", {})
    return {t.name: float(models.get(t.key, {}).get("accuracy", DEFAULT_ACCURACY[t.name])) for t in Tier}


def read_runs(
    paths: Iterable[Path], beta: float = 2.0, accuracy: dict[str, float] | None = None
) -> tuple[dict, list[FileReport]]:
    """Stream every file once, in order; damage and truncation are reported per file.

    Runs are keyed by run id (or (policy, source) for files without one) and
    labelled by :func:`label_runs`. Accuracy proxies come from each file's
    ``/rams/config`` unless ``accuracy`` is given.
    """
    runs: dict = {}
    with collector_paused():
        files = [read_file(path, runs, beta, accuracy) for path in paths]
    label_runs(list(runs.values()))
    return runs, files


def read_file(path: Path, runs: dict, beta: float = 2.0, accuracy: dict[str, float] | None = None) -> FileReport:
    """Add one file's frames to ``runs`` (created as they appear); returns what was read of it."""
    reader = RecordingReader(path)
    rep = FileReport(path)
    acc = dict(accuracy) if accuracy else dict(DEFAULT_ACCURACY)
    vru_conf = DEFAULT_VRU_CONF
    run_info: dict = {}
    run_id = None
    thresholds: tuple[float, float] | None = None
    pending_gt: dict[int, list[dict]] = {}
    current: RunStats | None = None
    msgs: list[dict] = []  # the batch of frames for current, and their ground truth
    gts: list[list[dict] | None] = []
    inference, ground_truth = messages.INFERENCE, messages.GROUND_TRUTH
    for topic, _t, d, error in reader.messages(TOPICS, decoders=reported_decoder):
        if d is None:
            rep.skip(error or "")
        elif topic == inference:
            key = run_id or (d["policy"], d["source"])
            run: RunStats | None = runs.get(key)
            if run is None:
                run = RunStats(d["policy"], d["source"], acc, beta, vru_conf, run=run_info)
                runs[key] = run
            if run.thresholds is None:
                run.thresholds = thresholds
            if run is not current:
                if msgs and current is not None:
                    current.add_frames(msgs, gts)
                msgs, gts = [], []
                current = run
            msgs.append(d)
            gts.append(pending_gt.pop(d["seq"], None))
            if len(msgs) == BATCH:
                run.add_frames(msgs, gts)
                msgs, gts = [], []
        elif topic == ground_truth:
            pending_gt[d["seq"]] = d["objects"]
        elif topic == messages.CONFIG:
            run_info = d.get("run") or {}
            run_id = run_info.get("id") or None
            if not accuracy:
                cfg = d["config"]
                acc = _accuracies(cfg)
                vru_conf = float(cfg.get("policy", {}).get("vru_conf", DEFAULT_VRU_CONF))
        elif topic == messages.CALIBRATION:
            thresholds = (float(d["theta_low"]), float(d["theta_high"]))
        elif topic == messages.EVENTS:
            if d.get("kind") == "dropped-frames" and current is not None:
                current.dropped += int(d.get("detail", {}).get("count", 0))
    if msgs and current is not None:
        current.add_frames(msgs, gts)
    rep.messages, rep.truncated = reader.count, reader.cut
    rep.damaged(reader.damage)
    return rep


# ---------------------------------------------------------------- labels


def _fallback_label(policy: str, source: str) -> str:
    return f"{policy} @ {source.rstrip('/').split('/')[-1] or source}"


def _flat(obj: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in obj.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


_FLAG_KEYS = {"probe.enabled", "track.enabled", "deadline.deadline_ms"}  # shown as +probe etc.


def _extras(policy: dict) -> list[str]:
    """The options beyond the paper that are on: +probe, +track, +deadline."""
    out = []
    if policy.get("probe", {}).get("enabled"):
        out.append("+probe")
    if policy.get("track", {}).get("enabled"):
        out.append("+track")
    if policy.get("deadline", {}).get("deadline_ms", 0) > 0:
        out.append("+deadline")
    return out


def _relevant(policy: dict) -> dict[str, object]:
    """The options that act on this policy: its own table, vru_conf and the extras that are on."""
    name = policy.get("name", "")
    keep = {"vru_conf": policy.get("vru_conf")}
    for table in [name] + [x[1:] for x in _extras(policy)]:
        for k, v in _flat(policy.get(table, {})).items():
            keep[f"{table}.{k}"] = v
    return keep


def _layout(run: dict) -> str:
    """The run's input layout, with the overlap where it folds (``letterbox`` for files before layouts)."""
    layout = run.get("layout", "letterbox")
    return layout if layout == "letterbox" else f"{layout}:{run.get('fold_overlap', 0):g}"


def _short_sources(sources: set[str]) -> dict[str, str]:
    """Each source by its last path parts, as many as tell it from the others: ``image_2`` alone,
    ``kitti_half/training/image_2`` beside ``kitti/training/image_2``."""
    parts = {s: s.rstrip("/").split("/") for s in sources}
    out = {}
    for s, p in parts.items():
        n = 1
        while n < len(p) and any(q[-n:] == p[-n:] for o, q in parts.items() if o != s):
            n += 1
        out[s] = "/".join(p[-n:]) or s
    return out


def label_runs(runs: list[RunStats]) -> None:
    """Name each run by what differs: ``safety2 +probe @ profile:heavy``.

    A label the run was given (``rams replay --label``, the run's ``label``) is
    used as it is. Otherwise policy and extras always; an option only where runs
    of the same policy differ in it; the input layout where runs differ in it;
    pressure and source only where runs differ in them (source when nothing else
    tells runs apart, by as many trailing path parts as tell the sources apart);
    a short run id as a last resort.
    """
    pressures = {r.run.get("pressure") for r in runs}
    sources = _short_sources({r.source for r in runs})
    layouts = {_layout(r.run) for r in runs}
    for r in runs:
        if r.run.get("label"):
            r.label = str(r.run["label"])
            continue
        pol = r.run.get("policy") or {}
        head = " ".join([r.policy] + _extras(pol))
        same = [_flat(o.run.get("policy") or {}) for o in runs if o.policy == r.policy]
        diff = [
            f"{k.split('.')[-1]}={v}"
            for k, v in _relevant(pol).items()
            if k not in _FLAG_KEYS and len({repr(o.get(k)) for o in same}) > 1
        ]
        if len(layouts) > 1:
            diff.append(f"layout={_layout(r.run)}")
        where = []
        if len(pressures) > 1 and r.run.get("pressure"):
            where.append(r.run["pressure"])
        if len(sources) > 1 or not where:
            where.append(sources[r.source])
        r.label = " ".join([head] + diff) + " @ " + ", ".join(where)
    seen: dict[str, list[RunStats]] = {}
    for r in runs:
        seen.setdefault(r.label, []).append(r)
    for group in seen.values():
        if len(group) > 1:
            for r in group:
                r.label += f" #{(r.run.get('id') or '?')[:8]}"
