"""Idle-relative calibration: theta = R_idle + delta, persisted as JSON.

Calibrated once per host (``mode = "cached"``) and never from a busy device: a
measurement with theta_high >= max_theta_high or R_idle >= max_r_idle is
refused, the previous valid result (else the configured fallback) stays in
force, and the refusal travels on the result for the daemon to record. Values
read back (state file, a recording's /rams/calibration) are validated by the
config's rules; a bad state file is ignored and the host recalibrates.
"""

from __future__ import annotations

import json
import math
import os
import socket
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import structlog

from .atomicfile import write_atomic
from .config import CalibrationConfig
from .errors import CalibrationError, ConfigError, StopRequested
from .exitcodes import EX_TEMPFAIL
from .pressure import PressureSample
from .typedtoml import check_value, read_small_file

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class Calibration:
    """The thresholds in force and how they were obtained.

    ``r_idle``, ``min`` and ``max`` are NaN when nothing was measured (fixed,
    fallback) and null in JSON. ``mode``: measured, cached, fixed, fallback,
    forced (a busy measurement used on purpose: ``--force``), replay or given
    (an R_idle given on the command line: ``rams-experiments --r-idle``). ``rejected`` describes a busy
    measurement refused in favour of this result (for the calibration-rejected
    event); it is not part of the persisted or recorded form.
    """

    r_idle: float
    theta_low: float
    theta_high: float
    n: int
    std: float
    min: float
    max: float
    host: str
    time_unix: float
    signals: tuple[str, ...]
    mode: str
    attempts: int = 1
    rejected: dict | None = field(default=None, compare=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        del d["rejected"]
        d["signals"] = list(self.signals)
        return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data: Any, source: str = "calibration") -> Calibration:
        """Validate data read back from a file; unknown keys (schema_version, newer fields) are
        ignored, a missing, mistyped or out-of-range value raises CalibrationError naming it."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{source}: expected a JSON object, got {type(data).__name__}")
        problems: list[str] = []
        values: dict[str, Any] = {}
        for key, (tp, lo, hi, nullable) in _FIELDS.items():
            if key not in data:
                problems.append(f"{key}: missing")
            elif data[key] is None and nullable:
                values[key] = float("nan")
            else:
                values[key] = check_value(data[key], tp, key, problems, lo=lo, hi=hi)
        if not problems and not values["theta_low"] < values["theta_high"]:
            problems.append(
                f"theta_high: must be above theta_low ({values['theta_low']:g}), got {values['theta_high']:g}"
            )
        if problems:
            raise CalibrationError(f"{source}: invalid calibration: {'; '.join(problems)}")
        values["signals"] = tuple(values["signals"])
        return cls(**values)


# name: (type, lo, hi, nullable); theta = R_idle + delta with R_idle and delta in [0, 1]
_FIELDS: dict[str, tuple[Any, float | None, float | None, bool]] = {
    "r_idle": (float, 0.0, 1.0, True),
    "theta_low": (float, 0.0, 2.0, False),
    "theta_high": (float, 0.0, 2.0, False),
    "n": (int, 0, None, False),
    "std": (float, 0.0, 1.0, False),
    "min": (float, 0.0, 1.0, True),
    "max": (float, 0.0, 1.0, True),
    "host": (str, None, None, False),
    "time_unix": (float, None, None, False),
    "signals": (list[str], None, None, False),
    "mode": (str, None, None, False),
    "attempts": (int, 0, None, False),
}


def thresholds(r_idle: float, delta_low: float, delta_high: float) -> tuple[float, float]:
    """(theta_low, theta_high) = (R_idle + delta_low, R_idle + delta_high)."""
    return r_idle + delta_low, r_idle + delta_high


def sample_idle(
    sample: Callable[[], PressureSample],
    n: int,
    hz: float,
    sleep: Callable[[float], object] = time.sleep,
    should_stop: Callable[[], bool] = lambda: False,
    on_sample: Callable[[PressureSample], None] | None = None,
) -> list[PressureSample]:
    """One discarded warm-up sample, then ``n`` samples at ``hz``; StopRequested as soon as
    ``should_stop()`` (checked between samples: a SIGTERM must not wait for calibration).
    ``on_sample`` sees each kept sample (a progress bar)."""
    period = 1.0 / hz
    sample()
    out = []
    for _ in range(n):
        if should_stop():
            raise StopRequested("calibration interrupted by a stop request")
        sleep(period)
        out.append(sample())
        if on_sample:
            on_sample(out[-1])
    return out


def calibrate(
    sample: Callable[[], PressureSample],
    cfg: CalibrationConfig,
    hz: float,
    *,
    sleep: Callable[[float], object] = time.sleep,
    host: str | None = None,
    progress: Callable[[int], None] | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    on_sample: Callable[[PressureSample], None] | None = None,
) -> Calibration:
    """Sample idle pressure and derive thresholds, retrying while the device is not idle.

    ``progress(attempt)`` is called as each attempt starts, ``on_sample`` with each sample."""
    attempts = cfg.retries + 1
    for attempt in range(1, attempts + 1):
        if progress:
            progress(attempt)
        samples = sample_idle(sample, cfg.n_idle, hz, sleep, should_stop, on_sample)
        values = [s.r for s in samples]
        std = statistics.stdev(values) if len(values) > 1 else 0.0
        if std <= cfg.max_std or attempt == attempts:
            break
        log.warning(
            "calibration: device not idle, retrying", std=std, max_std=cfg.max_std, attempt=attempt, of=attempts
        )
    if std > cfg.max_std:
        log.warning("calibration: accepting a noisy idle sample", std=std, max_std=cfg.max_std)
    r_idle = statistics.fmean(values)
    lo, hi = thresholds(r_idle, cfg.delta_low, cfg.delta_high)
    return Calibration(
        r_idle=r_idle,
        theta_low=lo,
        theta_high=hi,
        n=len(values),
        std=std,
        min=min(values),
        max=max(values),
        host=host or socket.gethostname(),
        time_unix=time.time(),
        signals=samples[-1].available,
        mode="measured",
        attempts=attempt,
    )


def fixed_calibration(cfg: CalibrationConfig, host: str | None = None, mode: str = "fixed") -> Calibration:
    """Thresholds straight from the config (``mode = "fixed"``, and the fallback)."""
    return Calibration(
        r_idle=float("nan"),
        theta_low=cfg.theta_low,
        theta_high=cfg.theta_high,
        n=0,
        std=0.0,
        min=float("nan"),
        max=float("nan"),
        host=host or socket.gethostname(),
        time_unix=time.time(),
        signals=(),
        mode=mode,
        attempts=0,
    )


def busy_reason(cal: Calibration, cfg: CalibrationConfig) -> str | None:
    """Why a measurement shows a busy device (None when it is usable)."""
    if not cal.theta_high < cfg.max_theta_high:  # `not <` so that NaN is refused too
        return f"theta_high {cal.theta_high:.3f} >= max_theta_high {cfg.max_theta_high:g}"
    if not cal.r_idle < cfg.max_r_idle:
        return f"R_idle {cal.r_idle:.3f} >= max_r_idle {cfg.max_r_idle:g}"
    return None


class CalibrationBusy(CalibrationError):
    """A calibration asked for on purpose shows a busy device (exit 75: try again later).

    ``calibration`` is the refused result, ``reason`` the limit it broke."""

    exit_code = EX_TEMPFAIL

    def __init__(self, calibration: Calibration, reason: str, message: str | None = None):
        self.calibration, self.reason = calibration, reason
        super().__init__(message or f"result refused, the device is busy ({reason})")


def vet(cal: Calibration, cfg: CalibrationConfig, *, force: bool = False) -> Calibration:
    """The rule for a calibration someone asked for (`rams calibrate`, `rams-experiments`): ``cal`` if
    the device was idle; a busy one only with ``force``, marked ``mode = "forced"``; else CalibrationBusy.

    The daemon's :func:`accept` keeps earlier thresholds instead; here nothing earlier stands in, and
    thresholds measured on a busy device would pass for an idle baseline (the busy load then reads as
    idle, and heavier loads clip at R = 1 into one tier)."""
    reason = busy_reason(cal, cfg)
    if reason is None:
        return cal
    if not force:
        raise CalibrationBusy(cal, reason)
    log.warning("calibration: using a result taken on a busy device, as forced", reason=reason)
    return replace(cal, mode="forced")


def save(cal: Calibration, path: str | os.PathLike[str]) -> None:
    """Write atomically (a fresh temporary in the same directory, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(cal.to_dict(), indent=2, allow_nan=False) + "\n").encode())


def load(path: str | os.PathLike[str]) -> Calibration:
    """Read and validate a saved result; CalibrationError names the file and the bad field."""
    try:
        data = json.loads(read_small_file(path))
    except ConfigError as exc:
        raise CalibrationError(f"{path}: cannot read calibration state: {'; '.join(exc.problems)}") from None
    except (ValueError, RecursionError) as exc:  # ValueError covers JSON syntax and bad UTF-8
        raise CalibrationError(f"{path}: cannot read calibration state: {str(exc)[:120]}") from None
    return Calibration.from_dict(data, str(path))


def previous_result(cfg: CalibrationConfig, host: str) -> Calibration | None:
    """The saved result if it is valid for this host and was not taken on a busy device."""
    if not os.path.lexists(cfg.state_file):
        return None
    try:
        cal = load(cfg.state_file)
    except CalibrationError as exc:
        log.warning("calibration: ignoring invalid state file, recalibrating", error=str(exc))
        return None
    if cal.host != host:
        log.info("calibration: saved result is from another host", path=cfg.state_file, host=cal.host)
        return None
    reason = busy_reason(cal, cfg)
    if reason and cal.mode != "forced":
        log.warning("calibration: ignoring a saved result taken on a busy device", path=cfg.state_file, reason=reason)
        return None
    return cal


def accept(measured: Calibration, cfg: CalibrationConfig, previous: Calibration | None) -> Calibration:
    """The measurement if the device was idle; else the previous result (or the fallback
    thresholds), carrying the refused numbers in ``rejected``."""
    reason = busy_reason(measured, cfg)
    if reason is None:
        return measured
    kept = replace(previous, mode="cached") if previous else fixed_calibration(cfg, measured.host, mode="fallback")
    rejected = {
        "reason": reason,
        "r_idle": measured.r_idle,
        "theta_low": measured.theta_low,
        "theta_high": measured.theta_high,
        "std": measured.std,
        "n": measured.n,
        "max_theta_high": cfg.max_theta_high,
        "max_r_idle": cfg.max_r_idle,
        "kept": "previous" if previous else "fallback",
        "theta_low_in_force": kept.theta_low,
        "theta_high_in_force": kept.theta_high,
    }
    rejected = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in rejected.items()}
    log.warning(
        "calibration rejected: the device was busy (NANO would be unreachable); keeping earlier thresholds", **rejected
    )
    return replace(kept, rejected=rejected)


def resolve(
    cfg: CalibrationConfig,
    sample: Callable[[], PressureSample],
    hz: float,
    *,
    host: str | None = None,
    now: float | None = None,
    sleep: Callable[[float], object] = time.sleep,  # its result is ignored (Event.wait fits)
    should_stop: Callable[[], bool] = lambda: False,
) -> Calibration:
    """The calibration in force for ``calibration.mode`` (cached, boot or fixed)."""
    host = host or socket.gethostname()
    if cfg.mode == "fixed":
        return fixed_calibration(cfg, host)
    previous = previous_result(cfg, host)
    if cfg.mode == "cached" and previous is not None:
        age = (now if now is not None else time.time()) - previous.time_unix
        if cfg.max_age_s == 0 or 0 <= age <= cfg.max_age_s:
            log.info("calibration: reusing saved result", path=cfg.state_file, age_s=age)
            return replace(previous, mode="cached")
        log.info("calibration: saved result is too old", path=cfg.state_file, age_s=age)
    cal = accept(calibrate(sample, cfg, hz, sleep=sleep, host=host, should_stop=should_stop), cfg, previous)
    if cal.mode == "measured":
        try:
            save(cal, cfg.state_file)
        except OSError as exc:
            log.warning("calibration: cannot persist result", path=cfg.state_file, error=str(exc))
    return cal
