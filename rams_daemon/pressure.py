"""The resource-pressure index R(t) and the monitor thread that samples it."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import psutil
import structlog

from .config import MonitorConfig
from .sensors import THROTTLE_NOW, TempReader, ThrottleReader, open_temp_sensor, open_throttle, read_battery

log = structlog.get_logger(__name__)

DEFAULT_WEIGHTS = (0.50, 0.25, 0.15, 0.10)


def _clip01(x: float) -> float:
    return 0.0 if x < 0.0 else 1.0 if x > 1.0 else x


def pressure_index(
    cpu: float,
    mem: float,
    temp_c: float | None = None,
    battery: float | None = None,
    *,
    weights: tuple[float, float, float, float] = DEFAULT_WEIGHTS,
    t_min: float = 70.0,
    t_max: float = 90.0,
) -> float:
    """R = w_c*c + w_m*m + w_T*That + w_b*(1-b); an unavailable signal's weight goes to w_c.

    ``cpu``, ``mem`` and ``battery`` are in [0, 1], ``temp_c`` in deg C;
    None marks a signal unavailable.
    """
    w_c, w_m, w_t, w_b = weights
    r = w_m * _clip01(mem)
    if temp_c is None:
        w_c += w_t
    else:
        r += w_t * _clip01((temp_c - t_min) / (t_max - t_min))
    if battery is None:
        w_c += w_b
    else:
        r += w_b * (1.0 - _clip01(battery))
    return r + w_c * _clip01(cpu)


@dataclass(frozen=True, slots=True)
class PressureSample:
    """One monitor sample: R with its inputs, which signals were available, and when."""

    seq: int
    t: float  # time.monotonic() seconds
    r: float
    cpu: float
    mem: float
    temp_c: float | None
    battery: float | None
    available: tuple[str, ...]
    cpu_source: str
    throttled: int | None = None  # Raspberry Pi get_throttled flags, when read

    def to_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "t": self.t,
            "R": self.r,
            "c": self.cpu,
            "m": self.mem,
            "T": self.temp_c,
            "b": self.battery,
            "available": list(self.available),
            "cpu_source": self.cpu_source,
            "throttled": self.throttled,
        }


class PressureSource(Protocol):
    """Anything the controller can ask for the newest sample (the monitor, a script)."""

    def latest(self) -> PressureSample | None: ...


def _cpu_seconds() -> tuple[float, float]:
    """(busy, total) CPU seconds since boot over all cores; guest time is already in user."""
    t = psutil.cpu_times()
    total = sum(t) - getattr(t, "guest", 0.0) - getattr(t, "guest_nice", 0.0)
    return total - t.idle - getattr(t, "iowait", 0.0), total


class CpuMeter:
    """CPU utilisation in [0, 1]: ``system`` wide, or ``external`` (minus this process).

    Each meter keeps its own baseline, taken at construction, so its first
    reading covers construction to now. (psutil's ``cpu_percent`` keeps one
    baseline per thread for every caller: its first call in the monitor thread
    returned 0, and any other caller in that thread reset the meter's interval.)
    """

    def __init__(self, source: str = "external"):
        self.source = source
        self._proc = psutil.Process(os.getpid())
        self._last = (*_cpu_seconds(), self._own_seconds())
        self._value = 0.0

    def _own_seconds(self) -> float:
        t = self._proc.cpu_times()
        return t.user + t.system

    def read(self) -> float:
        busy, total, own = *_cpu_seconds(), self._own_seconds()
        busy0, total0, own0 = self._last
        if total <= total0:  # read again within one clock tick: nothing new to measure
            return self._value
        self._last = (busy, total, own)
        used = busy - busy0 - (own - own0 if self.source == "external" else 0.0)
        self._value = _clip01(used / (total - total0))
        return self._value


class PressureSampler:
    """Reads every signal once and computes R (no thread, no timing)."""

    def __init__(
        self,
        cfg: MonitorConfig,
        *,
        cpu: CpuMeter | None = None,
        temp: TempReader | None | str = "open",
        battery: Callable[[], float | None] | None = None,
        throttle: ThrottleReader | None | str = "open",
        clock: Callable[[], float] = time.monotonic,
    ):
        self.cfg = cfg
        self.cpu = cpu or CpuMeter(cfg.cpu_source)
        self.temp = open_temp_sensor(cfg.temp_sensor, cfg.thermal_root) if isinstance(temp, str) else temp
        self.battery: Callable[[], float | None] = battery or (
            (lambda: None) if cfg.battery == "off" else (lambda: read_battery(cfg.battery_on_ac))
        )
        if isinstance(throttle, str):  # "open"
            throttle = open_throttle(cfg.throttle_source) if cfg.throttle != "off" else None
        self.throttle = throttle
        self.clock = clock
        self._seq = 0

    def sample(self) -> PressureSample:
        cfg = self.cfg
        c = self.cpu.read()
        m = psutil.virtual_memory().percent / 100.0
        temp = self.temp.read() if self.temp else None
        bat = self.battery()
        flags = self.throttle.read() if self.throttle else None
        if flags is not None and cfg.throttle == "pressure" and flags & THROTTLE_NOW:
            temp = cfg.T_max  # throttled now: the thermal/power limit is reached
        available = ("cpu", "mem") + (("temp",) if temp is not None else ()) + (("battery",) if bat is not None else ())
        r = pressure_index(
            c, m, temp, bat, weights=(cfg.w_c, cfg.w_m, cfg.w_T, cfg.w_b), t_min=cfg.T_min, t_max=cfg.T_max
        )
        self._seq += 1
        return PressureSample(self._seq, self.clock(), r, c, m, temp, bat, available, self.cpu.source, flags)


class PressureMonitor:
    """A daemon thread sampling at ``hz``; ``latest()`` is the newest sample.

    ``on_sample`` (optional) is called from the monitor thread with each sample
    (the recorder uses it for ``/rams/pressure``).
    """

    def __init__(
        self, sampler: PressureSampler, hz: float, on_sample: Callable[[PressureSample], object] | None = None
    ):
        self.sampler = sampler
        self.period = 1.0 / hz
        self.on_sample = on_sample
        self._latest: PressureSample | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def latest(self) -> PressureSample | None:
        return self._latest

    def start(self) -> PressureMonitor:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="rams-monitor", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2 * self.period + 1.0)

    def __enter__(self) -> PressureMonitor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            try:
                sample = self.sampler.sample()
                self._latest = sample
                if self.on_sample:
                    self.on_sample(sample)
            except Exception:  # a sensor glitch must not kill the monitor
                log.exception("pressure sample failed")
            deadline += self.period
            delay = deadline - time.monotonic()
            if delay < 0:  # fell behind: skip missed slots rather than burst
                deadline = time.monotonic()
                delay = 0
            self._stop.wait(delay)
