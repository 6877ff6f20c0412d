"""A RAMS recording in the real viewer (Foxglove Studio 1.48 in headless Chromium) with the shipped layout.

The viewer's JSON Schema reader accepts less than JSON Schema (subset.py); a
schema it rejects leaves its topic unreadable, which only a real viewer shows.
Each test loads one page (5-35 s on 2 cores); the screenshots stay in the
test's tmp dir (``RAMS_SCREENSHOT_DIR`` copies the layout's there too, e.g.
docs/img for the docs).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from datetime import datetime, timezone
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from assets import RAMS, REPO, asset, dev_sets
from viewer.harness import Viewer, setup_viewer
from viewer.subset import CASES, unreadable

from rams_daemon.recording import messages

pytestmark = [pytest.mark.viewer, pytest.mark.slow]

LAYOUT = REPO / "docs" / "foxglove" / "rams-layout.json"


@pytest.fixture(scope="module")
def viewer() -> Viewer:
    v = setup_viewer()
    v.add_layout("rams-layout", json.loads(LAYOUT.read_text()))
    return v


def rfc3339(ns: int) -> str:
    """The viewer's ``time=`` deep link: a UTC time to the nanosecond."""
    day = datetime.fromtimestamp(ns // 10**9, timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{day}.{ns % 10**9:09d}Z"


def test_the_viewer_reads_exactly_the_measured_subset(viewer, tmp_path):
    path = tmp_path / "subset.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="rams tests")
        for name, (field, value, _) in CASES.items():
            schema = {"type": "object", "properties": {"f": field}, "$defs": {"X": {"type": "number"}}}
            channel = w.register_channel(
                f"/case/{name}", "json", w.register_schema(name, "jsonschema", json.dumps(schema).encode())
            )
            for i in (1, 2):
                data = json.dumps({} if value is None else {"f": value}).encode()
                w.add_message(channel, log_time=i * 10**9, publish_time=i * 10**9, data=data)
        w.finish()
    with viewer.serve({"subset.mcap": path}) as base:
        page = viewer.open(
            base,
            {"ds": "remote-file", "ds.url": f"{base}/rec/subset.mcap"},
            tmp_path / "subset.png",
            wait_for=tuple(f"/case/{n}\n" for n, (_, _, readable) in CASES.items() if readable),
        )
    rejected = {n for n in CASES if any(f"topic /case/{n} " in p for p in page.problems())}
    for name, (field, _, readable) in CASES.items():
        assert (name not in rejected) == readable, f"{name}: the viewer {'rejects' if readable else 'reads'} {field}"
        assert (f"/case/{name}\n" in page.text) == readable, f"{name}: listed or not, against the problems"
        assert (unreadable({"type": "object", "properties": {"f": field}}) == []) == readable, name


def record(tmp_path: Path) -> Path:
    """10 s of the demo clip through a real ``rams run``, with images and their boxes."""
    clip = asset("media", "vtest.avi")
    more = ("recording.images.enabled=true", "recording.images.annotations=true")
    cmd = [*RAMS, "run", "--source", f"file:{clip}", "--duration", "10", *dev_sets(tmp_path, *more)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-3000:]
    (path,) = (tmp_path / "rec").glob("rams-*.mcap")
    return path


def test_a_recording_opens_in_the_viewer_with_every_topic_readable_in_the_shipped_layout(viewer, tmp_path):
    path = record(tmp_path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        recorded = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        msgs = {t: [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=[t])] for t in recorded}
    assert set(recorded) == set(messages.TOPICS)
    end = summary.statistics.message_end_time
    # seek to the frame 2 s before the end: the panels show the messages up to it
    at, frame = min(msgs[messages.INFERENCE], key=lambda m: abs(m[0] - (end - 2 * 10**9)))
    (_, calibration), *_ = msgs[messages.CALIBRATION]
    event = [e for t, e in msgs[messages.EVENTS] if t <= at][-1]
    theta_high = str(calibration["theta_high"])  # JavaScript prints the same shortest repr
    with viewer.serve({"rec.mcap": path}) as base:
        page = viewer.open(
            base,
            {"ds": "remote-file", "ds.url": f"{base}/rec/rec.mcap", "layoutId": "rams-layout", "time": rfc3339(at)},
            tmp_path / "rams-layout.png",
            wait_for=(*recorded, "rams.Event @", theta_high),
            clicks=('css:button[title="Data source"]',),  # close the sidebar for the screenshot
            settle_s=3,
        )
    assert page.problems() == [], "\n".join(page.problems()[:20])
    listed = page.text_before_clicks
    for topic, schema in recorded.items():  # the Data source sidebar: each topic over its schema name
        assert f"{topic}\n{schema}\n" in listed, f"{topic} ({schema}) not listed:\n{listed}"
    panels = {p.split("\n", 1)[0]: p for p in page.panels}
    assert f"count\n{frame['n_detections']}" in panels["Detections per frame"]  # /rams/inference.n_detections
    assert f"θ high\n{theta_high}" in panels["Pressure R(t) and the calibrated thresholds"]  # the layout's script
    (events,) = [p for p in page.panels if p.startswith("rams.Event @")]
    assert f'kind\xa0\n"{event["kind"]}"' in events
    if os.environ.get("RAMS_SCREENSHOT_DIR"):
        shutil.copyfile(page.screenshot, Path(os.environ["RAMS_SCREENSHOT_DIR"]) / "foxglove-layout.png")
