from pathlib import Path

import psutil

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


def test_auto_falls_back_to_first_readable_zone(tmp_path):
    zone(tmp_path, 0, "acpitz", "not-a-number")
    zone(tmp_path, 1, "pch_skylake", "38000")
    reader = open_temp_sensor("sysfs:pch_skylake", tmp_path)
    assert reader.read() == 38.0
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
