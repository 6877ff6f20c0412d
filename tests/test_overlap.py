"""``inference.overlap``: the daemon letterboxes ahead and records off the loop thread, and
records exactly what the sequential daemon records."""

import json
import threading
from dataclasses import replace
from pathlib import Path

from mcap.reader import make_reader

from assets import asset, dev_overrides

from rams_daemon.daemon import Daemon, RunOptions, effective_config
from rams_daemon.pipeline import BaseSink
from rams_daemon.recording import messages
from rams_daemon.systemd import Notifier

KITTI = asset("data", "kitti_object", "training", "image_2")


def run_daemon(tmp: Path, overlap: bool, frames: int = 8, policy: str = "fixed-small", sinks=lambda daemon: ()):
    opts = RunOptions(
        "/dev/null",
        dev_overrides(tmp)
        + ["source.realtime=false", 'calibration.mode="fixed"', f"inference.overlap={str(overlap).lower()}"],
        source=f"dir:{KITTI}",
        policy=policy,  # a fixed tier by default: live pressure would make the two runs' tiers differ
        max_frames=frames,
    )
    d = Daemon(opts, effective_config(opts), Notifier(environ={}))
    d.sinks.extend(sinks(d))
    d.start()
    try:
        code = d.run()
    finally:
        d.shutdown()
    return d, code


def on_topics(paths, *topics):
    """The decoded messages of each topic, over the files in order."""
    out: dict[str, list] = {t: [] for t in topics}
    for path in paths:
        with open(path, "rb") as fh:
            for _, ch, msg in make_reader(fh).iter_messages(topics=list(topics)):
                out[ch.topic].append(json.loads(msg.data))
    return [out[t] for t in topics]


def recorded_file(path: Path):
    inference, events = on_topics([path], messages.INFERENCE, messages.EVENTS)
    return inference, [e["kind"] for e in events]


def recorded(directory: Path):
    inference, events = [], []
    for f in sorted(directory.glob("rams-*.mcap")):
        i, e = recorded_file(f)
        inference += i
        events += e
    return inference, events


def expected_misses(inference) -> int:
    """A prefetch misses where the tier differs from the one before (the first frame is prepared for MEDIUM)."""
    tiers = ["MEDIUM"] + [m["tier"] for m in inference]
    return sum(a != b for a, b in zip(tiers, tiers[1:]))


def detections(inference):
    return [(m["seq"], m["tier"], [(d["label"], round(d["conf"], 4)) for d in m["detections"]]) for m in inference]


def test_overlapped_daemon_records_every_frame_with_the_sequential_detections(tmp_path):
    seq_daemon, seq_code = run_daemon(tmp_path / "seq", overlap=False)
    ovl_daemon, ovl_code = run_daemon(tmp_path / "ovl", overlap=True)
    assert seq_code == ovl_code == 0
    seq, seq_events = recorded(tmp_path / "seq" / "rec")
    ovl, ovl_events = recorded(tmp_path / "ovl" / "rec")
    assert [m["seq"] for m in ovl] == list(range(1, 9))  # a folder is lossless: none dropped, in order
    assert detections(ovl) == detections(seq)
    pf = ovl_daemon.running.prefetcher
    assert seq_daemon.running.prefetcher is None
    assert (pf.hits, pf.misses) == (7, 1)  # the letterbox ran ahead on the worker; the first was for MEDIUM
    assert all(m["latency_ms"]["pre"] > 0 for m in ovl)  # measured where it ran
    assert ovl_events[-1] == seq_events[-1] == "stop"  # queued records flushed before the file closed


def test_overlapped_daemon_reloads_on_the_loop_thread(tmp_path):
    """A reload swaps the policy under the controller: it must not run on the prefetch worker."""
    where = []

    class AskReload(BaseSink):
        def __init__(self, daemon):
            self.daemon = daemon

        def on_step(self, step, frame):
            if step.frame_seq == 3:
                self.daemon.reload_event.set()

        def on_event(self, kind, detail):
            if kind == "reload":
                where.append(threading.current_thread().name)

    _, code = run_daemon(tmp_path, overlap=True, sinks=lambda d: [AskReload(d)])
    assert code == 0
    assert where == [threading.main_thread().name]


def test_overlapped_replay_records_what_the_sequential_replay_records(tmp_path, library, monkeypatch):
    """Replay honours the same switch: the input is read and letterboxed on the worker, nothing else changes."""
    from rams_daemon import load_config
    from rams_daemon.replay import open_input, replay, runner

    used = []

    class Spy(runner.Prefetcher):
        def close(self):
            used.append((self.hits, self.misses))
            super().close()

    monkeypatch.setattr(runner, "Prefetcher", Spy)
    out = {}
    for overlap in (False, True):
        cfg = load_config("/dev/null", dev_overrides(tmp_path) + [f"inference.overlap={str(overlap).lower()}"])
        path = tmp_path / f"overlap-{overlap}.mcap"
        summary = replay(
            open_input(KITTI.parent), cfg, out=path, library=library, policy="safety2", max_frames=10, progress=False
        )
        assert summary.frames == 10
        out[overlap], _ = recorded_file(path)
    assert detections(out[True]) == detections(out[False])
    assert [m["seq"] for m in out[True]] == list(range(1, 11))
    # safety2 switches tiers on the synthetic pressure: each switch is a miss, every other frame a hit
    assert len(used) == 1 and used[0] == (10 - expected_misses(out[True]), expected_misses(out[True]))


def test_a_reload_that_changes_the_policy_records_the_new_run_once_through_the_recorders_sink(tmp_path):
    """The daemon writes nothing past its sinks: the new /rams/config reaches the file through the
    RecorderSink (once), and every monitor sample reaches it once."""

    class ChangePolicy(BaseSink):
        def __init__(self, daemon):
            self.daemon = daemon

        def on_step(self, step, frame):
            if step.frame_seq == 3:  # as `rams run --policy` would give it after an edit of the file
                self.daemon.opts = replace(self.daemon.opts, policy="fixed-nano")
                self.daemon.reload_event.set()

    daemon, code = run_daemon(tmp_path, overlap=False, frames=8, sinks=lambda d: [ChangePolicy(d)])
    assert code == 0
    configs, pressure = on_topics(sorted((tmp_path / "rec").glob("rams-*.mcap")), messages.CONFIG, messages.PRESSURE)
    assert [c["config"]["policy"]["name"] for c in configs] == ["fixed-small", "fixed-nano"]
    assert configs[0]["run"]["id"] != configs[1]["run"]["id"]
    seqs = [p["seq"] for p in pressure]
    assert seqs and len(seqs) == len(set(seqs))  # each sample recorded once
