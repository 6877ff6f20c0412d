"""Log lines: JSON off a TTY; to the journal with the syslog priority journald files them at."""

import json
import os
import re
import subprocess

from assets import RAMS, asset, dev_sets

from rams_daemon.logsetup import to_journal

PRIORITY = re.compile(r"^<([0-7])>(.*)$")  # what journald's stream reader strips (SyslogLevelPrefix=yes)
LEVELS = {"error": 3, "warning": 4, "info": 6, "debug": 7}


def test_only_the_journals_own_stream_counts_as_the_journal(tmp_path):
    with open(tmp_path / "log", "w") as stream:
        st = os.fstat(stream.fileno())
        assert to_journal(stream, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"})
        assert not to_journal(stream, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino + 1}"})  # inherited, redirected
        assert not to_journal(stream, {})


def _run(tmp_path, journal: bool) -> list[str]:
    log = tmp_path / ("journal" if journal else "file")
    with open(log, "w") as stderr:
        st = os.fstat(stderr.fileno())
        env = {k: v for k, v in os.environ.items() if k != "JOURNAL_STREAM"}
        if journal:
            env["JOURNAL_STREAM"] = f"{st.st_dev}:{st.st_ino}"
        sets = dev_sets(tmp_path / f"{log.name}-run", "calibration.max_r_idle=0.000001", "source.realtime=false")
        res = subprocess.run(
            RAMS
            + ["run", "--config", "/dev/null", *sets, "--max-frames", "3"]
            + ["--source", f"dir:{asset('data', 'kitti_object', 'training', 'image_2')}"],
            stderr=stderr,
            stdout=subprocess.DEVNULL,
            env=env,
            timeout=120,
        )
    assert res.returncode == 0
    return log.read_text().splitlines()


def test_journald_reads_each_lines_priority_back(tmp_path):
    lines = [line for line in _run(tmp_path, journal=True) if line.strip()]
    priorities = []
    for line in lines:
        m = PRIORITY.match(line)
        assert m, f"no priority prefix: {line[:120]}"
        record = json.loads(m.group(2))
        assert int(m.group(1)) == LEVELS[record["level"]], line[:160]
        priorities.append((int(m.group(1)), record["event"]))
    # the refused calibration is a warning: `journalctl -p warning` shows it
    assert any(p == 4 and "calibration rejected" in event for p, event in priorities)
    assert any(p == 6 for p, _ in priorities)


def test_a_log_redirected_to_a_file_stays_plain_json(tmp_path):
    lines = [line for line in _run(tmp_path, journal=False) if line.strip()]
    assert lines and all(json.loads(line)["level"] in LEVELS for line in lines)
