"""Pressure during replay: constant, synthetic load profiles, a recorded trace, or live.

Synthetic levels model a CPU load lambda on top of idle: ``R = R_idle + w_c * lambda``.
Each source reads the replay's clock (the time of the frame being replayed), as
the live monitor is read at the controller's time.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from pathlib import Path

import structlog

from ..calibration import Calibration
from ..errors import CalibrationError, DataError, NoInputError, RamsError
from ..loadgen import PROFILES, LoadSpecError, parse_steps
from ..pressure import PressureSample, PressureSource
from ..recording import damage, messages
from ..recording.read import RecordingReader

log = structlog.get_logger(__name__)


class PressureSpecError(RamsError):
    """A ``--pressure`` value that cannot be used."""


Clock = Callable[[], float]


class ScheduledPressure:
    """R as a function of replay time: a fresh sample (a new ``seq``) whenever the clock has moved."""

    def __init__(self, level_at: Callable[[float], float], name: str, *, clock: Clock):
        self.level_at = level_at
        self.name = name
        self.clock = clock
        self._t: float | None = None
        self._seq = 0

    def latest(self) -> PressureSample | None:
        t = self.clock()
        if t != self._t:
            self._t = t
            self._seq += 1
        r = min(1.0, max(0.0, self.level_at(t)))
        return PressureSample(self._seq, t, r, r, 0.0, None, None, ("synthetic",), self.name)


class TracePressure:
    """Pressure recorded in a RAMS MCAP (``/rams/pressure``), aligned by time from its start.

    The newest recorded sample at or before the replay time is served with its
    recorded age, so stalls on the device stay stalls in the replay. What is read
    back is validated by the config's rules: a sample with a missing, mistyped or
    out-of-range value is skipped (counted in ``skipped``); ``calibration`` holds
    the recorded calibration's clean fields, or None (with ``calibration_problem``
    and a warning) when it is invalid.
    """

    def __init__(self, path: Path, *, clock: Clock):
        self.name = f"trace:{path}"
        self.clock = clock
        self.samples: list[PressureSample] = []
        self.calibration: dict | None = None
        self.calibration_problem: str | None = None
        self.skipped = 0
        self.damaged_chunks = 0
        self.damage: list[str] = []  # each damaged place (and a cut end), by byte offset
        problems: list[str] = []
        try:
            reader = RecordingReader(path)
            for topic, _t, d, error in reader.messages({messages.PRESSURE, messages.CALIBRATION}):
                if topic == messages.PRESSURE:
                    sample = _sample(d, error, problems)
                    if sample is None:
                        self.skipped += 1
                    else:
                        self.samples.append(sample)
                elif self.calibration is None and self.calibration_problem is None:
                    self._read_calibration(path, d, error)
        except (DataError, NoInputError) as exc:
            raise PressureSpecError(f"cannot read pressure trace: {exc}") from None
        self.damaged_chunks = reader.damaged_chunks
        self.damage = [str(d) for d in reader.damage] + ([reader.cut] if reader.cut else [])
        if reader.damage:  # the samples of a damaged chunk are missing: the replay sees a monitor gap there
            log.warning("trace: damaged chunks skipped", path=str(path), damage=damage.summary(reader.damage))
        if self.skipped:
            log.warning(
                f"trace: skipped invalid {messages.PRESSURE} samples",
                path=str(path),
                skipped=self.skipped,
                first_problem=problems[0] if problems else None,
            )
        if not self.samples:
            raise PressureSpecError(
                f"{path}: no valid {messages.PRESSURE} samples" + (f" ({problems[0]})" if problems else "")
            )
        self.samples.sort(key=lambda s: s.t)
        self.t0 = self.samples[0].t
        self._times = [s.t - self.t0 for s in self.samples]

    def _read_calibration(self, path: Path, d: dict | None, error: str | None) -> None:
        try:
            if d is None:
                raise CalibrationError(error or "does not decode")
            self.calibration = Calibration.from_dict(d, f"{path}: {messages.CALIBRATION}").to_dict()
        except CalibrationError as exc:
            self.calibration_problem = str(exc)[:300]
            log.warning(
                "trace: ignoring its recorded calibration, using thresholds from --r-idle and the config",
                error=self.calibration_problem,
            )

    def latest(self) -> PressureSample | None:
        i = bisect.bisect_right(self._times, self.clock()) - 1
        if i < 0:
            return None
        s = self.samples[i]
        # re-express the sample's time on the replay clock, keeping its age
        return PressureSample(s.seq, s.t - self.t0, s.r, s.cpu, s.mem, s.temp_c, s.battery, s.available, s.cpu_source)


def _sample(d: dict | None, error: str | None, problems: list[str]) -> PressureSample | None:
    """One recorded sample, or None (its problem appended) when the codec refused it."""
    if d is None:
        problems.append((error or "does not decode")[:300])
        return None
    return PressureSample(
        d["seq"],
        d["t"],
        d["R"],
        d["c"],
        d["m"],
        d["T"],
        d["b"],
        tuple(d["available"]),
        d["cpu_source"],
        d.get("throttled"),
    )


def _const(spec: str, arg: str, r_idle: float, w_c: float, clock: Clock) -> PressureSource:
    try:
        value = float(arg)
    except ValueError:
        value = float("nan")
    if not 0.0 <= value <= 1.0:  # also refuses nan
        raise PressureSpecError(f"--pressure {spec}: expected const:<R in [0,1]>")
    return ScheduledPressure(lambda t: value, spec, clock=clock)


def _profile(spec: str, name: str, r_idle: float, w_c: float, clock: Clock) -> PressureSource:
    if name in PROFILES:
        lam = PROFILES[name]
        return ScheduledPressure(lambda t: r_idle + w_c * lam, spec, clock=clock)
    if name.startswith("steps:"):
        try:
            steps = parse_steps(name[6:])
        except LoadSpecError as exc:
            raise PressureSpecError(f"--pressure {spec}: {exc}") from None
        times = [s[0] for s in steps]

        def level(t: float) -> float:
            i = max(0, bisect.bisect_right(times, t) - 1)
            return r_idle + w_c * steps[i][1]

        return ScheduledPressure(level, spec, clock=clock)
    raise PressureSpecError(f"--pressure {spec}: unknown profile (have {', '.join(PROFILES)}, or steps:0:0,5:0.8,...)")


def _trace(spec: str, path: str, r_idle: float, w_c: float, clock: Clock) -> PressureSource:
    return TracePressure(Path(path), clock=clock)


# ``--pressure KIND:ARG`` -> factory(spec, ARG, r_idle, w_c, clock); ``live`` is the real monitor (the caller's).
SPECS: dict[str, Callable[[str, str, float, float, Clock], PressureSource]] = {
    "const": _const,
    "profile": _profile,
    "trace": _trace,
}


def make_pressure(spec: str, r_idle: float, w_c: float, *, clock: Clock) -> PressureSource:
    """The replay pressure source for ``--pressure``, read at ``clock`` (the replay's time)."""
    kind, colon, arg = spec.partition(":")
    factory = SPECS.get(kind) if colon else None
    if factory is None:
        raise PressureSpecError(f"--pressure {spec}: expected live, const:R, profile:NAME or trace:FILE.mcap")
    return factory(spec, arg, r_idle, w_c, clock)
