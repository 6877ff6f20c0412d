import threading
import time

import psutil
import pytest

from rams_daemon import pressure_index
from rams_daemon.config import MonitorConfig
from rams_daemon.pressure import CpuMeter, PressureMonitor, PressureSampler


class FixedCpu:
    source = "system"

    def __init__(self, value):
        self.value = value

    def read(self):
        return self.value


def test_all_signals():
    # 0.5*0.4 + 0.25*0.6 + 0.15*((80-70)/20) + 0.10*(1-0.8)
    assert pressure_index(0.4, 0.6, 80.0, 0.8) == pytest.approx(0.2 + 0.15 + 0.075 + 0.02)


def test_missing_temperature_weight_goes_to_cpu():
    assert pressure_index(0.4, 0.6, None, 0.8) == pytest.approx(0.65 * 0.4 + 0.25 * 0.6 + 0.02)


def test_missing_battery_weight_goes_to_cpu():
    assert pressure_index(0.4, 0.6, 80.0, None) == pytest.approx(0.6 * 0.4 + 0.15 + 0.075)


def test_missing_both():
    assert pressure_index(0.4, 0.6) == pytest.approx(0.75 * 0.4 + 0.25 * 0.6)


def test_bounds_stay_in_unit_interval():
    assert pressure_index(1.0, 1.0, 200.0, 0.0) == pytest.approx(1.0)
    assert pressure_index(0.0, 0.0, 20.0, 1.0) == 0.0
    assert pressure_index(1.0, 1.0) == pytest.approx(1.0)


@pytest.mark.parametrize("temp, expected", [(70.0, 0.0), (90.0, 0.15), (60.0, 0.0), (100.0, 0.15), (75.0, 0.0375)])
def test_temperature_normalisation_clips(temp, expected):
    assert pressure_index(0.0, 0.0, temp, 1.0) == pytest.approx(expected)


def test_custom_weights_and_range():
    r = pressure_index(0.0, 0.0, 85.0, 1.0, weights=(0.4, 0.2, 0.4, 0.0), t_min=80, t_max=90)
    assert r == pytest.approx(0.2)


def test_sampler_records_available_signals_and_seq():
    cfg = MonitorConfig(cpu_source="system")
    s = PressureSampler(cfg, cpu=FixedCpu(0.5), temp=None, battery=lambda: None)
    a, b = s.sample(), s.sample()
    assert (a.seq, b.seq) == (1, 2) and b.t >= a.t
    assert a.available == ("cpu", "mem")
    assert a.r == pytest.approx(pressure_index(0.5, a.mem))
    assert a.cpu_source == "system"
    s2 = PressureSampler(cfg, cpu=FixedCpu(0.5), temp=None, battery=lambda: 0.5)
    assert s2.sample().available == ("cpu", "mem", "battery")


def _burn(cpu_s):
    """Spin until this process has used ``cpu_s`` more CPU seconds; its share of all cores meanwhile."""
    proc = psutil.Process()
    ncpu = psutil.cpu_count() or 1
    c0, w0 = sum(proc.cpu_times()[:2]), time.monotonic()
    while sum(proc.cpu_times()[:2]) - c0 < cpu_s:
        sum(i * i for i in range(10000))
    return (sum(proc.cpu_times()[:2]) - c0) / ((time.monotonic() - w0) * ncpu)


def test_real_cpu_meter_first_reading_measures_since_construction():
    """The first reading covers construction to now (psutil's first is 0), in any thread, and
    two meters do not reset each other (psutil keeps one baseline per thread for all callers)."""
    system, external = CpuMeter("system"), CpuMeter("external")
    own = _burn(0.3)
    assert own > 0.0
    read = {}
    reader = threading.Thread(target=lambda: read.update(system=system.read(), external=external.read()))
    reader.start()  # the monitor reads in its own thread, not the one that built the meter
    reader.join()
    assert read["system"] >= 0.8 * own, (read, own)
    assert read["external"] <= read["system"] - 0.5 * own, (read, own)  # our own burn left out


def test_real_sampler_reads_cpu():
    s = PressureSampler(MonitorConfig(), temp=None, battery=lambda: None)
    sample = s.sample()
    assert 0.0 <= sample.cpu <= 1.0 and 0.0 <= sample.r <= 1.0
    assert sample.cpu_source == "external"


class SimulatedTime:
    """The monitor thread's clock and its stop event on simulated time: each wait moves the clock on by
    the delay asked for, and the event is set once the clock reaches ``end`` (the run's length)."""

    def __init__(self, end):
        self.now, self.end, self.stopped, self.waits = 0.0, end, False, []

    def monotonic(self):
        return self.now

    def is_set(self):
        return self.stopped

    def clear(self):
        self.stopped = False

    def set(self):
        self.stopped = True

    def wait(self, delay):
        self.waits.append(delay)
        self.now += delay
        self.stopped = self.stopped or self.now >= self.end - 1e-9
        return self.stopped


def test_monitor_thread_samples_at_rate(monkeypatch):
    import types

    import rams_daemon.pressure

    sim = SimulatedTime(end=0.5)
    monkeypatch.setattr(rams_daemon.pressure, "time", types.SimpleNamespace(monotonic=sim.monotonic))
    s = PressureSampler(MonitorConfig(), cpu=FixedCpu(0.1), temp=None, battery=lambda: None, clock=sim.monotonic)
    seen = []
    mon = PressureMonitor(s, hz=50.0, on_sample=seen.append)
    mon._stop = sim
    mon.start()
    mon._thread.join(timeout=10)
    mon.stop()
    assert len(seen) == 25  # 0.5 s at 50 Hz: at 0, 0.02, ..., 0.48
    assert [x.t for x in seen] == pytest.approx([0.02 * i for i in range(25)])
    assert sim.waits == pytest.approx([0.02] * 25)  # one period each, none skipped or doubled
    assert mon.latest().seq == seen[-1].seq
    assert [x.seq for x in seen] == list(range(1, 26))
