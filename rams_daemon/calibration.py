"""Idle-relative calibration: theta = R_idle + delta, persisted as JSON."""

from __future__ import annotations

import json
import os
import socket
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional

import structlog

from .config import CalibrationConfig
from .errors import CalibrationError, StopRequested
from .pressure import PressureSample

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class Calibration:
    """The thresholds in force and how they were obtained."""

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

    def to_dict(self) -> dict:
        d = asdict(self)
        d["signals"] = list(self.signals)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Calibration":
        data = dict(data)
        data["signals"] = tuple(data.get("signals", ()))
        return cls(**data)


def thresholds(r_idle: float, delta_low: float, delta_high: float) -> tuple[float, float]:
    """(theta_low, theta_high) = (R_idle + delta_low, R_idle + delta_high)."""
    return r_idle + delta_low, r_idle + delta_high


def sample_idle(sample: Callable[[], PressureSample], n: int, hz: float,
                sleep: Callable[[float], None] = time.sleep,
                should_stop: Callable[[], bool] = lambda: False) -> list[PressureSample]:
    """One discarded warm-up sample, then ``n`` samples at ``hz``; StopRequested as soon as
    ``should_stop()`` (checked between samples: a SIGTERM must not wait for calibration)."""
    period = 1.0 / hz
    sample()
    out = []
    for _ in range(n):
        if should_stop():
            raise StopRequested("calibration interrupted by a stop request")
        sleep(period)
        out.append(sample())
    return out


def calibrate(sample: Callable[[], PressureSample], cfg: CalibrationConfig, hz: float, *,
              sleep: Callable[[float], None] = time.sleep, host: Optional[str] = None,
              progress: Optional[Callable[[int], None]] = None,
              should_stop: Callable[[], bool] = lambda: False) -> Calibration:
    """Sample idle pressure and derive thresholds, retrying while the device is not idle."""
    attempts = cfg.retries + 1
    for attempt in range(1, attempts + 1):
        if progress:
            progress(attempt)
        samples = sample_idle(sample, cfg.n_idle, hz, sleep, should_stop)
        values = [s.r for s in samples]
        std = statistics.stdev(values) if len(values) > 1 else 0.0
        if std <= cfg.max_std or attempt == attempts:
            break
        log.warning("calibration: device not idle, retrying", std=std, max_std=cfg.max_std,
                    attempt=attempt, of=attempts)
    if std > cfg.max_std:
        log.warning("calibration: accepting a noisy idle sample", std=std, max_std=cfg.max_std)
    r_idle = statistics.fmean(values)
    lo, hi = thresholds(r_idle, cfg.delta_low, cfg.delta_high)
    if hi >= 1.0:
        log.warning("calibration: theta_high >= 1.0, NANO is unreachable", r_idle=r_idle,
                    theta_high=hi)
    return Calibration(r_idle=r_idle, theta_low=lo, theta_high=hi, n=len(values), std=std,
                       min=min(values), max=max(values), host=host or socket.gethostname(),
                       time_unix=time.time(), signals=samples[-1].available, mode="measured",
                       attempts=attempt)


def fixed_calibration(cfg: CalibrationConfig, host: Optional[str] = None) -> Calibration:
    """Thresholds straight from the config (``mode = "fixed"``)."""
    return Calibration(r_idle=float("nan"), theta_low=cfg.theta_low, theta_high=cfg.theta_high,
                       n=0, std=0.0, min=float("nan"), max=float("nan"),
                       host=host or socket.gethostname(), time_unix=time.time(), signals=(),
                       mode="fixed", attempts=0)


def save(cal: Calibration, path: str | os.PathLike[str]) -> None:
    """Write atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(cal.to_dict(), indent=2) + "\n")
    os.replace(tmp, path)


def load(path: str | os.PathLike[str]) -> Calibration:
    try:
        return Calibration.from_dict(json.loads(Path(path).read_text()))
    except (OSError, ValueError, TypeError) as exc:
        raise CalibrationError(f"{path}: cannot read calibration state: {exc}") from None


def resolve(cfg: CalibrationConfig, sample: Callable[[], PressureSample], hz: float, *,
            host: Optional[str] = None, now: Optional[float] = None,
            sleep: Callable[[float], None] = time.sleep,
            should_stop: Callable[[], bool] = lambda: False) -> Calibration:
    """The calibration in force for ``calibration.mode`` (boot, cached or fixed)."""
    host = host or socket.gethostname()
    if cfg.mode == "fixed":
        return fixed_calibration(cfg, host)
    if cfg.mode == "cached" and Path(cfg.state_file).exists():
        try:
            cached = load(cfg.state_file)
            age = (now if now is not None else time.time()) - cached.time_unix
            if cached.host == host and 0 <= age <= cfg.max_age_s:
                log.info("calibration: reusing cached result", path=cfg.state_file, age_s=age)
                return Calibration.from_dict({**cached.to_dict(), "mode": "cached"})
            log.info("calibration: cached result is stale or from another host",
                     path=cfg.state_file, age_s=age, host=cached.host)
        except CalibrationError as exc:
            log.warning("calibration: ignoring unreadable cache", error=str(exc))
    cal = calibrate(sample, cfg, hz, sleep=sleep, host=host, should_stop=should_stop)
    try:
        save(cal, cfg.state_file)
    except OSError as exc:
        log.warning("calibration: cannot persist result", path=cfg.state_file, error=str(exc))
    return cal
