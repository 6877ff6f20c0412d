"""Temperature and battery readers (psutil first, sysfs thermal zones as fallback)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil

# psutil sensor names in order of preference: Pi 5, Intel, AMD, Jetson (sysfs type names).
PREFERRED_PSUTIL = ("cpu_thermal", "coretemp", "k10temp", "zenpower", "cpu-thermal", "soc_thermal")
# sysfs thermal zone types that denote the CPU (Pi 5: cpu-thermal; Jetson Orin: cpu-thermal/CPU-therm).
PREFERRED_ZONES = ("cpu-thermal", "cpu_thermal", "CPU-therm", "x86_pkg_temp", "soc_thermal")


@dataclass(frozen=True)
class TempReader:
    """Reads one CPU temperature in degrees Celsius; ``read()`` is None when unavailable."""

    name: str
    read: Callable[[], float | None]


def _read_zone(path: Path) -> float | None:
    try:
        return int(path.read_text().strip()) / 1000.0
    except (OSError, ValueError):
        return None


def thermal_zones(root: Path) -> dict[str, Path]:
    """Map each zone's ``type`` to its ``temp`` file under a sysfs thermal root."""
    zones: dict[str, Path] = {}
    for zone in sorted(root.glob("thermal_zone*")):
        try:
            kind = (zone / "type").read_text().strip()
        except OSError:
            continue
        if (zone / "temp").exists():
            zones.setdefault(kind, zone / "temp")
    return zones


def _psutil_reader(name: str) -> TempReader | None:
    def read() -> float | None:
        temps: dict[str, list[Any]] = getattr(psutil, "sensors_temperatures", lambda: {})()
        entries = temps.get(name) or []
        return float(entries[0].current) if entries else None

    return TempReader(f"psutil:{name}", read) if read() is not None else None


def _zone_reader(root: Path, kind: str) -> TempReader | None:
    path = thermal_zones(root).get(kind)
    if path is None or _read_zone(path) is None:
        return None
    return TempReader(f"sysfs:{kind}", lambda: _read_zone(path))


def open_temp_sensor(spec: str, thermal_root: str | Path = "/sys/class/thermal") -> TempReader | None:
    """Open the configured temperature sensor.

    ``spec`` is ``auto`` (preferred psutil sensors, then preferred sysfs zones,
    then the first readable zone), ``none``, ``psutil:NAME`` or ``sysfs:TYPE``.
    Returns None when no sensor is found (the T signal is then unavailable).
    """
    root = Path(thermal_root)
    if spec == "none":
        return None
    if spec.startswith("psutil:"):
        return _psutil_reader(spec.split(":", 1)[1])
    if spec.startswith("sysfs:"):
        return _zone_reader(root, spec.split(":", 1)[1])
    for name in PREFERRED_PSUTIL:
        reader = _psutil_reader(name)
        if reader:
            return reader
    zones = thermal_zones(root)
    for kind in PREFERRED_ZONES + tuple(zones):
        reader = _zone_reader(root, kind)
        if reader:
            return reader
    return None


def read_battery(on_ac: str = "ignore") -> float | None:
    """Battery charge in [0, 1], or None (no battery, or on AC with ``on_ac='ignore'``)."""
    battery = getattr(psutil, "sensors_battery", lambda: None)()
    if battery is None:
        return None
    if battery.power_plugged and on_ac == "ignore":
        return None
    return max(0.0, min(1.0, battery.percent / 100.0))


# Raspberry Pi firmware get_throttled bits (the low nibble is "now", bits 16-19 "since boot").
UNDER_VOLTAGE, FREQ_CAPPED, THROTTLED, SOFT_TEMP_LIMIT = 0x1, 0x2, 0x4, 0x8
THROTTLE_NOW = UNDER_VOLTAGE | FREQ_CAPPED | THROTTLED | SOFT_TEMP_LIMIT
PI_THROTTLE_SYSFS = (
    "/sys/devices/platform/soc/soc:firmware/get_throttled",
    "/sys/devices/platform/soc/soc:firmware/raspberrypi-hwmon/get_throttled",
)


def describe_throttle(flags: int) -> list[str]:
    names = {
        UNDER_VOLTAGE: "under-voltage",
        FREQ_CAPPED: "arm-frequency-capped",
        THROTTLED: "throttled",
        SOFT_TEMP_LIMIT: "soft-temperature-limit",
    }
    now = [n for bit, n in names.items() if flags & bit]
    past = [f"{n}-occurred" for bit, n in names.items() if flags & (bit << 16)]
    return now + past


def parse_throttled(text: str) -> int:
    """``throttled=0x50005`` (vcgencmd) or ``50005`` / ``0x50005`` (sysfs) -> int."""
    value = text.strip().split("=")[-1]
    return int(value, 16)


@dataclass(frozen=True)
class ThrottleReader:
    name: str
    read: Callable[[], int | None]


def open_throttle(
    spec: str, sysfs_paths: tuple[str, ...] = PI_THROTTLE_SYSFS, run: Callable[[list[str]], str] | None = None
) -> ThrottleReader | None:
    """The Pi's throttling flags: ``auto`` (sysfs, then vcgencmd), ``vcgencmd``, ``sysfs:PATH``, ``none``."""
    import shutil
    import subprocess

    def sysfs(path: Path) -> ThrottleReader | None:
        def read() -> int | None:
            try:
                return parse_throttled(path.read_text())
            except (OSError, ValueError):
                return None

        return ThrottleReader(f"sysfs:{path}", read) if read() is not None else None

    def vcgencmd() -> ThrottleReader | None:
        runner = run or (lambda cmd: subprocess.run(cmd, capture_output=True, text=True, timeout=2, check=True).stdout)
        if run is None and not shutil.which("vcgencmd"):
            return None

        def read() -> int | None:
            try:
                return parse_throttled(runner(["vcgencmd", "get_throttled"]))
            except (OSError, ValueError, subprocess.SubprocessError):
                return None

        return ThrottleReader("vcgencmd", read) if read() is not None else None

    if spec == "none":
        return None
    if spec.startswith("sysfs:"):
        return sysfs(Path(spec[6:]))
    if spec == "vcgencmd":
        return vcgencmd()
    for p in sysfs_paths:
        reader = sysfs(Path(p))
        if reader:
            return reader
    return vcgencmd()
