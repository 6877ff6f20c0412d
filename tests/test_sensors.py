from pathlib import Path

import psutil
import pytest

from rams_daemon.sensors import open_temp_sensor, thermal_zones


def zone(root: Path, n: int, kind: str, millideg: str) -> None:
    z = root / f"thermal_zone{n}"
    z.mkdir(parents=True)
    (z / "type").write_text(kind + "\n")
    (z / "temp").write_text(millideg + "\n")


def test_sysfs_pi5_layout(tmp_path):
    # Raspberry Pi 5: a single zone of type cpu-thermal.
    zone(tmp_path, 0, "cpu-thermal", "51850")
    reader = open_temp_sensor("sysfs:cpu-thermal", tmp_path)
    assert reader.name == "sysfs:cpu-thermal" and reader.read() == 51.85


def test_auto_prefers_cpu_zone_over_others(tmp_path, monkeypatch):
    # Jetson Orin style: several zones, the CPU one is not first; no psutil sensors.
    monkeypatch.setattr(psutil, "sensors_temperatures", lambda: {})
    zone(tmp_path, 0, "gpu-thermal", "40000")
    zone(tmp_path, 1, "CPU-therm", "47500")
    zone(tmp_path, 2, "soc0-thermal", "45000")
    reader = open_temp_sensor("auto", tmp_path)
    assert reader.name == "sysfs:CPU-therm" and reader.read() == 47.5


def test_auto_prefers_psutil_cpu_thermal(tmp_path, monkeypatch):
    entry = type("T", (), {"current": 62.0})()
    monkeypatch.setattr(psutil, "sensors_temperatures", lambda: {"acpitz": [entry], "cpu_thermal": [entry]})
    zone(tmp_path, 0, "cpu-thermal", "40000")
    reader = open_temp_sensor("auto", tmp_path)
    assert reader.name == "psutil:cpu_thermal" and reader.read() == 62.0


def test_auto_falls_back_to_first_readable_zone(tmp_path, monkeypatch):
    # no psutil sensors and no CPU zone: the first zone that reads, skipping one that does not
    monkeypatch.setattr(psutil, "sensors_temperatures", lambda: {})
    zone(tmp_path, 0, "acpitz", "not-a-number")
    zone(tmp_path, 1, "pch_skylake", "38000")
    zone(tmp_path, 2, "iwlwifi_1", "45000")
    reader = open_temp_sensor("auto", tmp_path)
    assert reader.name == "sysfs:pch_skylake" and reader.read() == 38.0
    assert open_temp_sensor("sysfs:acpitz", tmp_path) is None


def test_none_and_missing(tmp_path):
    assert open_temp_sensor("none", tmp_path) is None
    assert open_temp_sensor("sysfs:cpu-thermal", tmp_path) is None
    assert thermal_zones(tmp_path / "absent") == {}


def test_reading_follows_the_file(tmp_path):
    zone(tmp_path, 0, "cpu-thermal", "50000")
    reader = open_temp_sensor("sysfs:cpu-thermal", tmp_path)
    (tmp_path / "thermal_zone0" / "temp").write_text("81000\n")
    assert reader.read() == 81.0
    (tmp_path / "thermal_zone0" / "temp").unlink()
    assert reader.read() is None


from rams_daemon.config import MonitorConfig  # noqa: E402
from rams_daemon.pressure import PressureSampler  # noqa: E402
from rams_daemon.sensors import describe_throttle, open_throttle, parse_throttled  # noqa: E402


def pi5_firmware(root: Path, value: str) -> Path:
    # Raspberry Pi OS bookworm, Pi 5: /sys/devices/platform/soc/soc:firmware/get_throttled holds hex
    path = root / "sys/devices/platform/soc/soc:firmware/get_throttled"
    path.parent.mkdir(parents=True)
    path.write_text(value + "\n")
    return path


def test_throttle_flags_from_sysfs_and_vcgencmd(tmp_path):
    path = pi5_firmware(tmp_path, "50005")
    reader = open_throttle("auto", sysfs_paths=(str(path),))
    assert reader.name.startswith("sysfs:") and reader.read() == 0x50005
    assert describe_throttle(0x50005) == ["under-voltage", "throttled", "under-voltage-occurred", "throttled-occurred"]
    vc = open_throttle("vcgencmd", run=lambda cmd: "throttled=0x80008\n")
    assert vc.read() == 0x80008 and describe_throttle(vc.read()) == [
        "soft-temperature-limit",
        "soft-temperature-limit-occurred",
    ]
    assert parse_throttled("throttled=0x0") == 0
    assert open_throttle("auto", sysfs_paths=(str(tmp_path / "absent"),), run=lambda c: "garbage") is None
    assert open_throttle("none") is None


def test_throttle_as_pressure_signal(tmp_path):
    path = pi5_firmware(tmp_path, "0")
    cfg = MonitorConfig(throttle="pressure", throttle_source=f"sysfs:{path}", temp_sensor="none")

    class Cpu:
        source = "system"

        def read(self):
            return 0.0

    s = PressureSampler(cfg, cpu=Cpu(), battery=lambda: None)
    calm = s.sample()
    assert calm.throttled == 0 and calm.temp_c is None and "temp" not in calm.available
    path.write_text("0x4\n")  # throttled now
    hot = s.sample()
    assert hot.throttled == 4 and hot.temp_c == cfg.T_max and "temp" in hot.available
    assert hot.r == pytest.approx(calm.r + 0.15, abs=1e-3)  # w_T * That with That = 1
    path.write_text("0x40000\n")  # only "occurred": not now
    assert s.sample().temp_c is None
