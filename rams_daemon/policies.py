"""The switching policies: threshold, predictive, adaptive, safety, safety2, fixed baselines.

Every policy answers ``decide(pressure, now=..., frame_size=...)`` with a tier
and the reason for it (``select_tier``: the tier alone), and learns from
``observe(detections, t=..., frame_size=...)``. ``pressure`` is a
:class:`~rams_daemon.pressure.PressureSample` (or a bare float, taken as a new
sample each call). State advances once per monitor sample (by ``seq``):
a frame that sees the sample of the previous frame does not advance it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import asdict
from typing import Any

from .config import POLICY_NAMES, PolicyConfig
from .pressure import PressureSample
from .tiers import SwitchReason, Tier
from .tracker import Track, VruTracker
from .vru import VRU_LABELS
from .yolo import Detection

# Float slack for the inclusive window edge (t - t_vru <= window_s).
_EDGE_EPS = 1e-9

Pressure = PressureSample | float


def raw_tier(r: float, theta_low: float, theta_high: float) -> Tier:
    """MEDIUM if R < theta_low; SMALL if theta_low <= R < theta_high; else NANO."""
    if r < theta_low:
        return Tier.MEDIUM
    if r < theta_high:
        return Tier.SMALL
    return Tier.NANO


def sample_std(values: Sequence[float]) -> float:
    """Sample standard deviation (n - 1 denominator); 0 for fewer than 2 values.

    Plain floats: statistics.stdev is exact but ~40x slower on the per-sample path.
    """
    n = len(values)
    if n < 2:
        return 0.0
    mean = math.fsum(values) / n
    return math.sqrt(math.fsum((x - mean) ** 2 for x in values) / (n - 1))


def vru_events(detections: Iterable[Detection], conf_floor: float = 0.25) -> list[Detection]:
    """Detections that count as a VRU event (VRU label, confidence >= floor)."""
    return [d for d in detections if d.label in VRU_LABELS and d.conf >= conf_floor]


class Policy:
    """Base: turns each monitor sample into a committed tier; fixed policies override."""

    name = "policy"

    def __init__(self, theta_low: float, theta_high: float, *, vru_conf: float = 0.25):
        self.theta_low, self.theta_high, self.vru_conf = theta_low, theta_high, vru_conf
        self._seq: int | None = None
        self._auto_seq = 0
        self._tier = Tier.SMALL

    # -- sample bookkeeping
    def _as_sample(self, pressure: Pressure) -> tuple[int, float, float]:
        if isinstance(pressure, PressureSample):
            return pressure.seq, pressure.t, pressure.r
        self._auto_seq -= 1  # negative, so never equal to a monitor seq
        return self._auto_seq, time.monotonic(), float(pressure)

    def decide(
        self,
        pressure: Pressure,
        recent_detections: Sequence[Detection] = (),
        *,
        now: float | None = None,
        frame_size: tuple[int, int] | None = None,
    ) -> tuple[Tier, SwitchReason]:
        """Tier for the next inference and why: ``pressure`` or ``vru-lock``.

        ``recent_detections`` are observed first (for callers that do not call
        :meth:`observe` themselves); ``now`` is the frame time (default: the
        sample's time), used by the VRU window.
        """
        seq, t, r = self._as_sample(pressure)
        now = t if now is None else now
        if recent_detections:
            self.observe(recent_detections, t=now, frame_size=frame_size)
        if seq != self._seq:
            self._seq = seq
            self._tier = self._update(r)
        out = self._override(self._tier, now)
        return out, "pressure" if out == self._tier else "vru-lock"

    def select_tier(
        self,
        pressure: Pressure,
        recent_detections: Sequence[Detection] = (),
        *,
        now: float | None = None,
        frame_size: tuple[int, int] | None = None,
    ) -> Tier:
        """The tier of :meth:`decide` alone."""
        return self.decide(pressure, recent_detections, now=now, frame_size=frame_size)[0]

    def observe(
        self, detections: Sequence[Detection], *, t: float | None = None, frame_size: tuple[int, int] | None = None
    ) -> None:
        """Learn from one inference's detections (only the VRU policies use them)."""

    def lock(self, now: float) -> Tier | None:
        """The VRU lock tier in force at ``now`` (a floor for the output), or None."""
        return None

    @property
    def committed(self) -> Tier:
        """The pressure-driven (base) tier, before any VRU override."""
        return self._tier

    def _update(self, r: float) -> Tier:
        raise NotImplementedError

    def _override(self, base: Tier, now: float) -> Tier:
        return base


class FixedPolicy(Policy):
    def __init__(self, tier: Tier, theta_low: float = 0.0, theta_high: float = 1.0, **kw: Any):
        super().__init__(theta_low, theta_high, **kw)
        self.tier = self._tier = tier
        self.name = f"fixed-{tier.key}"

    def _update(self, r: float) -> Tier:
        return self.tier


class ThresholdPolicy(Policy):
    """Raw tier with W-sample hysteresis against the committed tier (initially SMALL)."""

    name = "threshold"

    def __init__(self, theta_low: float, theta_high: float, *, hysteresis: int = 3, **kw: Any):
        super().__init__(theta_low, theta_high, **kw)
        self.hysteresis = hysteresis
        self.counter = 0

    def _update(self, r: float) -> Tier:
        raw = raw_tier(r, self.theta_low, self.theta_high)
        if raw == self._tier:
            self.counter = 0
            return self._tier
        self.counter += 1
        if self.counter >= self.hysteresis:
            self.counter = 0
            return raw
        return self._tier


class PredictivePolicy(Policy):
    """Raw tier of the EWMA forecast Rhat(t) = alpha R(t) + (1-alpha) Rhat(t-1), Rhat(0)=R(0)."""

    name = "predictive"

    def __init__(self, theta_low: float, theta_high: float, *, alpha: float = 0.35, **kw: Any):
        super().__init__(theta_low, theta_high, **kw)
        self.alpha = alpha
        self.forecast: float | None = None

    def _alpha(self, r: float) -> float:
        return self.alpha

    def _update(self, r: float) -> Tier:
        alpha = self._alpha(r)
        self.forecast = r if self.forecast is None else alpha * r + (1.0 - alpha) * self.forecast
        return raw_tier(self.forecast, self.theta_low, self.theta_high)


class AdaptivePolicy(PredictivePolicy):
    """Predictive with alpha(t) from the sample std of the last K raw samples."""

    name = "adaptive"

    def __init__(
        self,
        theta_low: float,
        theta_high: float,
        *,
        alpha_min: float = 0.10,
        alpha_max: float = 0.70,
        sigma_0: float = 0.30,
        k: int = 15,
        **kw: Any,
    ):
        super().__init__(theta_low, theta_high, alpha=alpha_min, **kw)
        self.alpha_min, self.alpha_max, self.sigma_0 = alpha_min, alpha_max, sigma_0
        self.window: deque[float] = deque(maxlen=k)
        self.last_alpha = alpha_min

    def _alpha(self, r: float) -> float:
        self.window.append(r)
        sigma = sample_std(self.window)
        frac = min(1.0, max(0.0, sigma / self.sigma_0))
        self.last_alpha = self.alpha_min + (self.alpha_max - self.alpha_min) * frac
        return self.last_alpha


class SafetyPolicy(ThresholdPolicy):
    """Threshold base; within ``window_s`` of the last VRU event, at least SMALL.

    With ``track`` (TrackParams, enabled), an IoU-tracked VRU that is alive
    (matched within ``window_s``) also holds a lock, for at most
    ``track.max_hold_s`` after the track's first sighting. The lock in force
    is the higher of the two: the track extends the paper's window, never
    shortens it, and ``max_hold_s`` bounds only the extension.
    """

    name = "safety"

    def __init__(self, theta_low: float, theta_high: float, *, window_s: float = 0.5, track: Any = None, **kw: Any):
        super().__init__(theta_low, theta_high, **kw)
        self.window_s = window_s
        self.t_vru = -math.inf
        self.tracker = VruTracker(track.iou, window_s) if track is not None and track.enabled else None
        self.max_hold_s = track.max_hold_s if self.tracker else math.inf
        self.frame_size: tuple[int, int] | None = None

    def _record_vru(self, vrus: list[Detection], frame_size: tuple[int, int] | None) -> None:
        pass

    def observe(
        self, detections: Sequence[Detection], *, t: float | None = None, frame_size: tuple[int, int] | None = None
    ) -> None:
        t = time.monotonic() if t is None else t
        vrus = vru_events(detections, self.vru_conf)
        if self.tracker is not None:
            self.tracker.update([d.box for d in vrus], t)
            self.frame_size = frame_size or self.frame_size
        if vrus:
            self.t_vru = t
            self._record_vru(vrus, frame_size)

    def held_tracks(self, now: float) -> list[Track]:
        """Tracks that hold the lock now (track mode only)."""
        assert self.tracker is not None
        return [tr for tr in self.tracker.alive(now) if now - tr.first_seen <= self.max_hold_s + _EDGE_EPS]

    def _window_lock(self) -> Tier:
        return Tier.SMALL

    def _track_lock(self, held: list[Track]) -> Tier:
        return Tier.SMALL

    def lock(self, now: float) -> Tier | None:
        """max(window lock, track lock), each only while in force."""
        locks = []
        if now - self.t_vru <= self.window_s + _EDGE_EPS:
            locks.append(self._window_lock())
        if self.tracker is not None:
            held = self.held_tracks(now)
            if held:
                locks.append(self._track_lock(held))
        return max(locks, default=None)

    def _override(self, base: Tier, now: float) -> Tier:
        lock = self.lock(now)
        return base if lock is None else max(base, lock)


class Safety2Policy(SafetyPolicy):
    """Two-level lock: MEDIUM for a near VRU (box area >= A_theta), else SMALL.

    The area is the paper's A_d, (x2-x1)(y2-y1) in the frame's own pixels, so
    A_theta = 8000 px^2 means what the paper tuned it for on KITTI. With
    ``area_ref_width`` (0 = off) the area is first rescaled to a frame of that
    width, so a threshold tuned on one camera carries to another. The window
    lock uses the last VRU frame's largest box; the track lock the held
    tracks' largest recent boxes (a small NANO box of a person MEDIUM saw large).
    """

    name = "safety2"

    def __init__(
        self, theta_low: float, theta_high: float, *, area_threshold: float = 8000.0, area_ref_width: int = 0, **kw: Any
    ):
        super().__init__(theta_low, theta_high, **kw)
        self.area_threshold, self.area_ref_width = area_threshold, area_ref_width
        self.a_vru = 0.0

    def _record_vru(self, vrus: list[Detection], frame_size: tuple[int, int] | None) -> None:
        self.a_vru = reference_area(max(d.area for d in vrus), frame_size, self.area_ref_width)

    def _near_far(self, area: float) -> Tier:
        return Tier.MEDIUM if area >= self.area_threshold else Tier.SMALL

    def _window_lock(self) -> Tier:
        return self._near_far(self.a_vru)

    def _track_lock(self, held: list[Track]) -> Tier:
        area = max(tr.largest_recent_area for tr in held)
        return self._near_far(reference_area(area, self.frame_size, self.area_ref_width))


def reference_area(area_px: float, frame_size: tuple[int, int] | None, area_ref_width: int) -> float:
    """Box area in frame pixels, rescaled to a frame ``area_ref_width`` wide when that is set (> 0)."""
    if not area_ref_width or not frame_size:
        return area_px
    return area_px * (area_ref_width / frame_size[0]) ** 2


POLICIES: dict[str, type[Policy]] = {  # the policies by name (the fixed baselines are "fixed-<tier>")
    "threshold": ThresholdPolicy,
    "predictive": PredictivePolicy,
    "adaptive": AdaptivePolicy,
    "safety": SafetyPolicy,
    "safety2": Safety2Policy,
}


def make_policy(name: str, theta_low: float, theta_high: float, **params: Any) -> Policy:
    """Build a policy by name; ``params`` are that policy's parameters (see ``[policy.NAME]``)."""
    if name.startswith("fixed-"):
        try:
            tier = Tier.parse(name[len("fixed-") :])
        except ValueError:
            raise ValueError(f"unknown policy {name!r} (expected one of {', '.join(POLICY_NAMES)})") from None
        return FixedPolicy(tier, theta_low, theta_high, **params)
    try:
        cls = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r} (expected one of {', '.join(POLICY_NAMES)})") from None
    return cls(theta_low, theta_high, **params)


def policy_from_config(cfg: PolicyConfig, theta_low: float, theta_high: float, name: str | None = None) -> Policy:
    """The configured policy (or ``name``) with its ``[policy.NAME]`` parameters."""
    name = name or cfg.name
    params: dict[str, Any] = {"vru_conf": cfg.vru_conf}
    if name in POLICIES:
        params.update(asdict(getattr(cfg, name)))
    if name in ("safety", "safety2") and cfg.track.enabled:
        params["track"] = cfg.track
    return make_policy(name, theta_low, theta_high, **params)
