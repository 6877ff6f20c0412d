"""Process-level faults of ``rams run``: silent stops, restart loops, signals during start-up.

Each test runs the real daemon as a subprocess (real models, sources, MCAP)
and asserts what systemd would see: the exit code, the time to stop, the log.
"""

import json
import os
import signal
import socket
import subprocess
import time

import cv2
import numpy as np
import pytest
from sources.test_sources import huge_png
from test_daemon import frames_processed, log_events, read_recordings, start, status_now, wait_for

from assets import RAMS, asset, dev_overrides, dev_sets

pytestmark = pytest.mark.slow


def image_dir(path, names):
    """A folder with ``names``: ``ok`` a small real PNG, ``huge`` an oversized header, ``junk`` no image."""
    path.mkdir()
    for i, kind in enumerate(names):
        f = path / f"{i:03d}.png"
        if kind == "ok":
            cv2.imwrite(str(f), np.full((48, 64, 3), 40 * i, np.uint8))
        else:
            f.write_bytes(huge_png() if kind == "huge" else b"not a png")
    return path


# ------------------------------------------------------------ exceptions inside a source


def test_oversized_png_in_a_folder_is_skipped_and_the_rest_is_processed(tmp_path):
    folder = image_dir(tmp_path / "img", ["ok", "huge", "ok"])
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.realtime=false")
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]
    _, inference = read_recordings(tmp_path / "rec")
    assert len(inference) == 2  # before: the capture thread died on the second file
    assert any(
        e.get("event") == "unreadable image skipped" and "CV_IO_MAX_IMAGE_PIXELS" in e["error"] for e in log_events(err)
    )


def test_source_that_fails_for_good_exits_non_zero(tmp_path):
    proc = start(
        tmp_path,
        "gst:no_such_element_rams ! appsink",
        "--set",
        "source.reconnect_attempts=2",
        "--set",
        "source.reconnect_initial_s=0.1",
    )
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 69, err[-3000:]  # EX_UNAVAILABLE; before: 0 ("source ended"), so no restart
    assert any(e.get("event") == "source failed for good" for e in log_events(err))


def test_folder_without_a_readable_image_is_exit_65_after_a_few_tries(tmp_path):
    folder = image_dir(tmp_path / "img", ["huge"])
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.realtime=false", "--set", "source.reconnect_initial_s=0.1")
    out, err = proc.communicate(timeout=180)  # reconnect_attempts 0 (forever) is for live sources
    assert proc.returncode == 65, err[-3000:]  # before: retried forever
    events = log_events(err)
    assert len([e for e in events if e.get("event") == "source failed, retrying"]) == 2
    assert any(e.get("event") == "source yielded no frame" for e in events)


# ------------------------------------------------------------ no busy loop on unreadable images


def test_looping_folder_of_unreadable_images_backs_off_and_stops_on_time(tmp_path):
    folder = image_dir(tmp_path / "img", ["junk", "junk", "junk"])
    proc = start(
        tmp_path,
        f"dir:{folder}",
        "--set",
        "source.loop=true",
        "--duration",
        "4",
        "--set",
        "source.reconnect_initial_s=0.2",
        "--set",
        "source.reconnect_max_s=1.0",
    )
    # before: "connected" while spinning over the same three files
    seen = set()
    wait_for(lambda: seen.add(status_now(tmp_path / "run").get("source_state")) or proc.poll() is not None, 120)
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 75, err[-3000:]  # no frame in 4 s: EX_TEMPFAIL (earlier: rc 134, then 0)
    assert "reconnecting" in seen and "connected" not in seen, seen
    events = log_events(err)
    skipped = [e for e in events if e.get("event") == "unreadable image skipped"]
    retries = [e for e in events if e.get("event") == "source failed, retrying"]
    assert 1 <= len(skipped) <= 3 and 1 <= len(retries) <= 6  # before: 685,670 lines in 13 s
    assert [e["retry_in_s"] for e in retries[:3]] == [0.2, 0.4, 0.8][: len(retries[:3])]


# ------------------------------------------------------------ SIGHUP never kills the daemon

BAD_RELOADS = {
    "5000-digit integer": "[recording]\nmax_file_bytes = " + "9" * 5000 + "\n",
    "3000 nested [": "[policy]\nname = " + "[" * 3000 + "]" * 3000 + "\n",
    "NUL in a path": '[monitor]\nthermal_root = "thermal\\u0000b"\n',
    "400-digit float": '[policy]\nname = "safety2"\n[policy.safety2]\narea_threshold = ' + "9" * 400 + ".0\n",
}


def test_sighup_with_files_that_break_the_parser_or_loader_keeps_the_old_config(tmp_path):
    cfg = tmp_path / "rams.toml"
    cfg.write_text('[policy]\nname = "safety2"\n')
    args = RAMS + [
        "run",
        "--config",
        str(cfg),
        "--source",
        "gst:videotestsrc is-live=true ! video/x-raw,width=160,height=120,framerate=20/1",
        *dev_sets(tmp_path, "daemon.status_interval_s=0.3", 'logging.format="json"'),
    ]
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: frames_processed(tmp_path) >= 3 or proc.poll() is not None, 120)
        for name, text in BAD_RELOADS.items():
            cfg.write_text(text)
            proc.send_signal(signal.SIGHUP)
            before = frames_processed(tmp_path)
            assert wait_for(
                lambda before=before: frames_processed(tmp_path) >= before + 5 or proc.poll() is not None, 60
            )
            assert proc.poll() is None, f"SIGHUP with a {name} killed the daemon"
        cfg.write_text('[policy]\nname = "fixed-nano"\n')  # a good file is still applied after all that
        proc.send_signal(signal.SIGHUP)
        assert wait_for(lambda: '"fixed-nano"' in (tmp_path / "run" / "status.json").read_text(), 60)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    events = log_events(err)
    rejected = [e for e in events if e.get("event") == "reload rejected, keeping the running configuration"]
    assert len(rejected) >= 3 and all(e.get("error") for e in rejected)
    assert "Traceback" not in err
    reloads = [e for e in events if e.get("event") == "configuration reloaded"]
    assert reloads and reloads[-1]["applied"] == ["policy"]


# ------------------------------------------------------------ a bad recording directory


def run_with_record_dir(tmp_path, record_dir, as_user=None):
    args = RAMS + ["run", "--config", "/dev/null", "--source", "dir:/nonexistent", "--record-dir", str(record_dir)]
    for o in dev_overrides(tmp_path):
        if not o.startswith("recording.dir"):
            args += ["--set", o]
    preexec = None
    if as_user is not None:

        def preexec():
            os.setgroups([])
            os.setgid(as_user)
            os.setuid(as_user)

    return subprocess.run(args, capture_output=True, text=True, timeout=120, preexec_fn=preexec)


def assert_cantcreat(res, record_dir, reason):
    assert res.returncode == 73, res.stderr[-3000:]  # EX_CANTCREAT, before: traceback and 1
    assert "Traceback" not in res.stderr
    # (as nobody, onnxruntime's import may warn that it cannot persist its telemetry id)
    lines = [line for line in res.stderr.strip().splitlines() if "W:onnxruntime" not in line]
    assert len(lines) == 1 and lines[0].startswith("error: recording.dir"), res.stderr
    assert str(record_dir) in lines[0] and reason in lines[0], res.stderr


def test_record_dir_that_is_a_regular_file(tmp_path):
    target = tmp_path / "recordings"
    target.write_text("not a directory")
    assert_cantcreat(run_with_record_dir(tmp_path, target), target, "not a directory")
    assert target.read_text() == "not a directory"


def test_record_dir_whose_parent_is_a_regular_file(tmp_path):
    (tmp_path / "parent").write_text("x")
    target = tmp_path / "parent" / "recordings"
    assert_cantcreat(run_with_record_dir(tmp_path, target), target, "Not a directory")


def test_record_dir_on_a_read_only_filesystem(tmp_path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(mnt)], capture_output=True
        ).returncode
        != 0
    ):
        pytest.skip("mounting a read-only tmpfs needs root")
    try:
        assert_cantcreat(run_with_record_dir(tmp_path, mnt), mnt, "Read-only file system")
        assert_cantcreat(run_with_record_dir(tmp_path, mnt / "sub"), mnt / "sub", "Read-only file system")
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_record_dir_without_permission(tmp_path):
    import tempfile

    base = tempfile.mkdtemp(prefix="rams-perm-")
    try:
        target = os.path.join(base, "recordings")
        os.mkdir(target, 0o755)
        os.chmod(base, 0o755)
        if os.geteuid() == 0:  # root may write anywhere: run the daemon as nobody instead
            import pwd

            res = run_with_record_dir(tmp_path, target, as_user=pwd.getpwnam("nobody").pw_uid)
        else:
            os.chmod(target, 0o555)
            res = run_with_record_dir(tmp_path, target)
        assert_cantcreat(res, target, "Permission denied")
        assert os.listdir(target) == []
    finally:
        os.chmod(target, 0o755)
        import shutil

        shutil.rmtree(base)


def test_record_dir_that_goes_bad_later_degrades_recording_and_recovers(tmp_path):
    pytest.importorskip("gi", reason="python3-gi (Debian) is needed for gst: sources")
    proc = start(
        tmp_path,
        "gst:videotestsrc is-live=true ! video/x-raw,width=160,height=120,framerate=20/1",
        "--set",
        "recording.max_file_s=1",
        "--set",
        "recording.retry_s=0.5",
    )
    rec, moved = tmp_path / "rec", tmp_path / "rec.moved"
    status = lambda: json.loads((tmp_path / "run" / "status.json").read_text())  # noqa: E731
    try:
        assert wait_for(lambda: frames_processed(tmp_path) >= 3 or proc.poll() is not None, 120)
        rec.rename(moved)
        rec.write_text("a regular file where the directory was")
        assert wait_for(lambda: status()["recording"]["degraded"] or proc.poll() is not None, 60)
        before = frames_processed(tmp_path)
        assert wait_for(lambda: frames_processed(tmp_path) >= before + 5 or proc.poll() is not None, 60)
        assert proc.poll() is None  # perception goes on while recording is degraded
        rec.unlink()
        rec.mkdir()
        assert wait_for(lambda: status()["recording"]["degraded"] is None and status()["recording"]["file"], 60)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-3000:]
    kinds = [e.get("kind") for e in log_events(err) if e.get("event") == "recording event"]
    assert "recording-degraded" in kinds and "recording-resumed" in kinds
    assert list(rec.glob("rams-*.mcap"))


# ------------------------------------------------------------ SIGTERM during calibration


def test_calibration_stops_between_samples_when_asked():
    from rams_daemon import calibration as calib
    from rams_daemon.config import CalibrationConfig, MonitorConfig
    from rams_daemon.errors import StopRequested
    from rams_daemon.pressure import PressureSampler

    sampler = PressureSampler(MonitorConfig())
    taken = []

    def sample():
        taken.append(1)
        return sampler.sample()

    with pytest.raises(StopRequested):
        calib.calibrate(sample, CalibrationConfig(n_idle=1000), 1000.0, should_stop=lambda: len(taken) >= 3)
    assert len(taken) == 3  # not 1001


class NotifySocket:
    """A NOTIFY_SOCKET that collects what the daemon sends (READY=1, STATUS=...)."""

    def __init__(self, path):
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.setblocking(False)
        self.messages = []

    def poll(self):
        while True:
            try:
                self.messages += self.sock.recv(4096).decode().splitlines()
            except BlockingIOError:
                return self.messages


def test_sigterm_during_calibration_stops_promptly_without_a_recording(tmp_path):
    notify = NotifySocket(tmp_path / "notify.sock")
    # 250 samples at 10 Hz: calibration alone would take 25 s, over TimeoutStopSec = 20 s
    proc = start(
        tmp_path,
        f"dir:{tmp_path}",
        "--set",
        "calibration.n_idle=250",
        "--set",
        "monitor.hz=10",
        env={"NOTIFY_SOCKET": notify.path},
    )
    assert wait_for(lambda: "STATUS=calibrating" in notify.poll() or proc.poll() is not None, 120)
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    stopped_after_s = time.monotonic() - t0
    assert proc.returncode == 0, err[-3000:]
    assert stopped_after_s < 10, stopped_after_s  # before: ~25 s, then it opened a recording
    assert "READY=1" not in notify.poll() and "STOPPING=1" in notify.messages
    assert "STATUS=loading models" not in notify.messages
    assert not list((tmp_path / "rec").glob("*.mcap*"))
    assert "stopped before start-up finished" in out


# ------------------------------------------------------------ what systemd sees (real manager, sandboxed)

SYSTEMD_WATCH = """
    set -u
    u=rams.service
    show() { systemctl --user show $u -p "$1" --value; }
    systemctl --user start --no-block $u
    for i in $(seq 900); do
        [ "$(show NRestarts)" -ge 1 ] && break
        case "$(show ActiveState)" in failed|inactive) [ "$i" -gt 30 ] && break;; esac
        sleep 0.1
    done
    sleep 3  # RestartSec=1s: a restart loop would show here
    echo "NRESTARTS:$(show NRestarts) RESULT:$(show Result) STATUS:$(show ExecMainStatus)"
    systemctl --user stop $u
"""


def unit_with(tmp_path, *args):
    from test_systemd_unit import dev_unit

    unit = dev_unit(tmp_path)
    lines = [
        line + " " + " ".join(args) if line.startswith("ExecStart=") else line for line in unit.read_text().splitlines()
    ]
    unit.write_text("\n".join(lines) + "\n")
    return unit


def systemd_outcome(tmp_path, unit):
    from test_systemd_unit import sandbox

    res, log = sandbox(unit, SYSTEMD_WATCH, tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    line = res.stdout.split("NRESTARTS:")[1].splitlines()[0]
    restarts, result, status = line.replace("RESULT:", "").replace("STATUS:", "").split()
    return int(restarts), result, int(status)


def test_systemd_restarts_a_daemon_whose_source_failed_for_good(tmp_path):
    unit = unit_with(tmp_path, "--source 'gst:no_such_element_rams ! appsink'", "--set source.reconnect_attempts=1")
    restarts, _, _ = systemd_outcome(tmp_path, unit)
    assert restarts >= 1  # before: exit 0 "source ended", Restart=on-failure never fired


@pytest.mark.parametrize("kind, status", [("missing", 66), ("unreadable", 65)])
def test_systemd_does_not_restart_a_finite_input_that_cannot_work(tmp_path, kind, status):
    folder = tmp_path / "img" if kind == "missing" else image_dir(tmp_path / "img", ["junk"])
    unit = unit_with(
        tmp_path,
        f"--source dir:{folder}",
        "--set source.realtime=false",
        "--set source.loop=false",
        "--set source.reconnect_initial_s=0.1",
    )
    assert systemd_outcome(tmp_path, unit) == (0, "exit-code", status)


def test_systemd_does_not_restart_loop_on_a_bad_record_dir(tmp_path):
    bad = tmp_path / "recordings"
    bad.write_text("a regular file")
    unit = unit_with(tmp_path, f"--record-dir {bad}")
    restarts, result, status = systemd_outcome(tmp_path, unit)
    assert (restarts, result, status) == (0, "exit-code", 73)  # before: exit 1 and a restart loop


@pytest.mark.parametrize("uri", ["http://camera.local/stream", ""])
def test_a_bad_source_on_the_command_line_is_a_config_error(tmp_path, uri):
    sets = dev_sets(tmp_path)
    res = subprocess.run(
        [*RAMS, "run", "--config", "/dev/null", "--source", uri, "--record-dir", str(tmp_path / "rec"), *sets],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 78, res.stderr[-2000:]  # before: validated too late, then a source failure
    assert "source.uri" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "rec").exists() or not list((tmp_path / "rec").glob("*.mcap*"))


def test_record_dir_below_a_parent_that_may_not_be_searched(tmp_path):
    import pwd
    import shutil
    import tempfile

    if os.geteuid() != 0:
        pytest.skip("needs root to run the daemon as another user")
    base = tempfile.mkdtemp(prefix="rams-perm-")  # 0700, owned by root: nobody may not search it
    try:
        target = os.path.join(base, "recordings")
        res = run_with_record_dir(tmp_path, target, as_user=pwd.getpwnam("nobody").pw_uid)
        assert_cantcreat(res, target, "Permission denied")  # before: PermissionError traceback, exit 70
    finally:
        shutil.rmtree(base)


def test_status_dir_that_cannot_be_written_is_one_warning_not_one_per_status(tmp_path):
    (tmp_path / "plain").write_text("a regular file where the runtime directory's parent should be")
    proc = start(
        tmp_path,
        f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}",
        "--set",
        f'daemon.runtime_dir="{tmp_path / "plain" / "run"}"',
        "--set",
        "daemon.status_interval_s=0.1",
        "--set",
        "source.loop=true",
        "--max-frames",
        "20",
    )
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    warnings = [e for e in log_events(err) if e.get("event") == "cannot write status file"]
    assert len(warnings) == 1 and "Not a directory" in warnings[0]["error"]  # before: one every 0.1 s


# ------------------------------------------------------------ sources that would block or stall the loop


def test_fifo_in_an_image_folder_is_skipped_not_waited_on(tmp_path):
    from sources.test_sources import release_fifo

    folder = image_dir(tmp_path / "img", ["ok", "ok", "ok"])
    os.mkfifo(folder / "001b.png")  # sorts between two images
    proc = start(tmp_path, f"dir:{folder}", "--set", "source.realtime=false")
    try:
        out, err = proc.communicate(timeout=180)  # before: 1 frame, then blocked opening the FIFO forever
    finally:
        release_fifo(folder / "001b.png")
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err[-3000:]
    _, inference = read_recordings(tmp_path / "rec")
    assert len(inference) == 3
    (skip,) = [e for e in log_events(err) if e.get("event") == "unreadable image skipped"]
    assert skip["path"].endswith("001b.png") and skip["error"] == "is a FIFO, not a regular file"


def test_video_with_an_absurd_frame_rate_is_processed_and_says_so(tmp_path):
    from sources.test_sources import absurd_fps_video

    video = absurd_fps_video(tmp_path / "absurd.avi")
    proc = start(tmp_path, f"file:{video}", "--set", "source.loop=true", "--max-frames", "12", "--duration", "60")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    _, inference = read_recordings(tmp_path / "rec")
    assert len(inference) == 12  # before: one frame in 60 s, then the duration ended the run
    events = log_events(err)
    (warning,) = [e for e in events if e.get("event", "").startswith("video frame rate unknown or out of range")]
    assert warning["fps"] < 1e-9 and warning["level"] == "warning"
    assert not any(e.get("event") == "duration reached" for e in events)


# ------------------------------------------------------------ run limits are usage errors


@pytest.mark.parametrize(
    "args, message",
    [
        (["--duration", "-5"], "argument --duration: expected a finite number > 0, got '-5'"),
        (["--duration", "nan"], "argument --duration: expected a finite number > 0, got 'nan'"),
        (["--duration", "0"], "argument --duration: expected a finite number > 0, got '0'"),
        (["--max-frames", "-1"], "argument --max-frames: expected a whole number >= 1, got '-1'"),
        (["--max-frames", "0"], "argument --max-frames: expected a whole number >= 1, got '0'"),
    ],
    ids=["duration-negative", "duration-nan", "duration-zero", "max-frames-negative", "max-frames-zero"],
)
def test_run_limits_that_cannot_work_are_usage_errors_before_anything_starts(tmp_path, args, message):
    folder = image_dir(tmp_path / "img", ["ok"])
    res = subprocess.run(
        [*RAMS, "run", "--config", "/dev/null", "--source", f"dir:{folder}", *args, *dev_sets(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,  # before: --duration nan ran until killed, -5 and -1 ran and exited 75
    )
    assert res.returncode == 64, res.stderr[-2000:]  # EX_USAGE
    assert res.stderr.strip().splitlines() == [f"rams run: error: {message} (see rams run -h)"]
    assert not (tmp_path / "rec").exists()  # nothing started: no recording directory
