"""Pressure during replay: constant, synthetic load profiles, a recorded trace, or live.

Synthetic levels model a CPU load lambda on top of idle: ``R = R_idle + w_c * lambda``.
"""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Any, Optional

import structlog
from mcap.reader import NonSeekingReader

from ..calibration import Calibration
from ..errors import CalibrationError, RamsError
from ..loadgen import PROFILES, LoadSpecError, parse_steps
from ..pressure import PressureSample
from ..recording import messages

log = structlog.get_logger(__name__)

class PressureSpecError(RamsError):
    """A ``--pressure`` value that cannot be used."""


class ScheduledPressure:
    """A fresh sample at every replay step; R is a function of replay time."""

    def __init__(self, level_at, name: str):
        self.level_at = level_at
        self.name = name
        self.t = 0.0
        self._seq = 0

    def at(self, t: float) -> None:
        self.t = t
        self._seq += 1

    def latest(self) -> Optional[PressureSample]:
        r = min(1.0, max(0.0, self.level_at(self.t)))
        return PressureSample(self._seq, self.t, r, r, 0.0, None, None, ("synthetic",), self.name)


class TracePressure:
    """Pressure recorded in a RAMS MCAP (``/rams/pressure``), aligned by time from its start.

    The newest recorded sample at or before the replay time is served with its
    recorded age, so stalls on the device stay stalls in the replay. What is read
    back is validated by the config's rules: a sample with a missing, mistyped or
    out-of-range value is skipped (counted in ``skipped``); ``calibration`` holds
    the recorded calibration's clean fields, or None (with ``calibration_problem``
    and a warning) when it is invalid.
    """

    def __init__(self, path: Path):
        self.name = f"trace:{path}"
        self.samples: list[PressureSample] = []
        self.calibration: Optional[dict] = None
        self.calibration_problem: Optional[str] = None
        self.skipped = 0
        problems: list[str] = []
        decoders = messages.Decoders({messages.PRESSURE, messages.CALIBRATION})
        try:
            with open(path, "rb") as fh:
                for schema, ch, msg in NonSeekingReader(fh).iter_messages(log_time_order=False):
                    if ch.topic == messages.PRESSURE:
                        sample = _sample(decoders.for_channel(ch, schema), msg.data, problems)
                        if sample is None:
                            self.skipped += 1
                        else:
                            self.samples.append(sample)
                    elif ch.topic == messages.CALIBRATION and self.calibration is None \
                            and self.calibration_problem is None:
                        self._read_calibration(path, decoders.for_channel(ch, schema), msg.data)
        except OSError as exc:
            raise PressureSpecError(f"{path}: cannot read pressure trace: {exc.strerror}") from None
        except Exception as exc:  # truncated: keep what was read
            if not self.samples:
                raise PressureSpecError(f"{path}: no readable /rams/pressure samples ({exc})") from None
        if self.skipped:
            log.warning("trace: skipped invalid /rams/pressure samples", path=str(path),
                        skipped=self.skipped, first_problem=problems[0] if problems else None)
        if not self.samples:
            raise PressureSpecError(f"{path}: no valid /rams/pressure samples"
                                    + (f" ({problems[0]})" if problems else ""))
        self.samples.sort(key=lambda s: s.t)
        self.t0 = self.samples[0].t
        self._times = [s.t - self.t0 for s in self.samples]
        self.t = 0.0

    def _read_calibration(self, path: Path, decode: Any, data: bytes) -> None:
        try:
            self.calibration = Calibration.from_dict(decode(data), f"{path}: {messages.CALIBRATION}").to_dict()
        except (messages.BadRecord, CalibrationError) as exc:
            self.calibration_problem = str(exc)[:300]
            log.warning("trace: ignoring its recorded calibration, using thresholds from "
                        "--r-idle and the config", error=self.calibration_problem)

    def at(self, t: float) -> None:
        self.t = t

    def latest(self) -> Optional[PressureSample]:
        i = bisect.bisect_right(self._times, self.t) - 1
        if i < 0:
            return None
        s = self.samples[i]
        # re-express the sample's time on the replay clock, keeping its age
        return PressureSample(s.seq, s.t - self.t0, s.r, s.cpu, s.mem, s.temp_c, s.battery,
                              s.available, s.cpu_source)


def _sample(decode: Any, data: bytes, problems: list[str]) -> Optional[PressureSample]:
    """One recorded sample, or None (its problem appended) when the codec refuses it."""
    try:
        d = decode(data)
    except messages.BadRecord as exc:
        problems.append(str(exc)[:300])
        return None
    return PressureSample(d["seq"], d["t"], d["R"], d["c"], d["m"], d["T"], d["b"], tuple(d["available"]),
                          d["cpu_source"], d.get("throttled"))


def make_pressure(spec: str, r_idle: float, w_c: float):
    """Build the replay pressure source for ``--pressure`` (``live`` is handled by the caller)."""
    if spec.startswith("const:"):
        try:
            value = float(spec[6:])
        except ValueError:
            value = float("nan")
        if not 0.0 <= value <= 1.0:  # also refuses nan
            raise PressureSpecError(f"--pressure {spec}: expected const:<R in [0,1]>")
        return ScheduledPressure(lambda t: value, spec)
    if spec.startswith("profile:"):
        name = spec[8:]
        if name in PROFILES:
            lam = PROFILES[name]
            return ScheduledPressure(lambda t: r_idle + w_c * lam, spec)
        if name.startswith("steps:"):
            try:
                steps = parse_steps(name[6:])
            except LoadSpecError as exc:
                raise PressureSpecError(f"--pressure {spec}: {exc}") from None
            times = [s[0] for s in steps]

            def level(t: float) -> float:
                i = max(0, bisect.bisect_right(times, t) - 1)
                return r_idle + w_c * steps[i][1]

            return ScheduledPressure(level, spec)
        raise PressureSpecError(f"--pressure {spec}: unknown profile (have {', '.join(PROFILES)}, "
                                "or steps:0:0,5:0.8,...)")
    if spec.startswith("trace:"):
        return TracePressure(Path(spec[6:]))
    raise PressureSpecError(f"--pressure {spec}: expected live, const:R, profile:NAME or trace:FILE.mcap")
