"""The real viewer (Foxglove Studio 1.48, offline in headless Chromium) for tests.

Foxglove Studio 1.48 is what Lichtblick was forked from, and its JSON Schema
reader is the one both still run: what opens here without a "Player problem"
opens for users. ``viewer()`` sets it up once per machine with the shared
tools/foxglove-viewer/setup.sh into ``.cache/foxglove-viewer`` (npm packages,
and chromium via apt when root); ``Viewer.serve()`` serves it with files to
open, and ``Viewer.open()`` loads a URL (a recording, or a live
``ds=foxglove-websocket`` connection) with any layout a test gives it and
returns the console, the page's text and each panel's text. The viewer is
optional outside CI (the test skips, saying why); under ``CI=true`` a viewer
that cannot be set up fails the test.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from assets import REPO, assets_root

CACHE = REPO / ".cache" / "foxglove-viewer"
PAGE_JS = Path(__file__).with_name("page.js")
# main.js keeps its layouts in memory; the host page adds the test's layouts to that list
_LAYOUTS_ANCHOR = "new MemLayoutStorage([ramsLayout, ramsSyncLayout])"


def _unavailable(why: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"viewer unavailable under CI=true: {why}", pytrace=False)
    pytest.skip(f"viewer unavailable: {why}")


@dataclass
class Page:
    """What the viewer showed: console lines, the page's text, each panel's text, the screenshot."""

    logs: list[str]
    text_before_clicks: str  # the page once the awaited strings showed (or the time was up)
    missing: list[str]  # the awaited strings that never showed
    text: str  # after the clicks and settle_s
    panels: list[str]
    screenshot: Path
    elapsed_s: float

    def problems(self) -> list[str]:
        """The viewer's "Player problem" console lines (a schema it cannot parse, a message it cannot read)."""
        return [line for line in self.logs if "Player problem" in line]


class Viewer:
    def __init__(self, root: Path, tools: Path):
        self.root, self.tools, self.www = root, tools, root / "www"
        self.layouts: dict[str, dict] = {}

    def add_layout(self, layout_id: str, data: dict) -> None:
        """Offer ``data`` (Foxglove's layout JSON, as users import it) as ``layoutId=layout_id``."""
        self.layouts[layout_id] = data

    def _write_host(self) -> None:
        main = (self.www / "main.js").read_text()
        assert _LAYOUTS_ANCHOR in main, "the viewer's main.js no longer has the layout list the harness extends"
        (self.www / "rams-main.js").write_text(
            main.replace(_LAYOUTS_ANCHOR, _LAYOUTS_ANCHOR[:-2] + ", ...window.RAMS_LAYOUTS])")
        )
        saved = "2000-01-01T00:00:00.000Z"
        layouts = [
            {"id": i, "name": i, "permission": "CREATOR_WRITE", "baseline": {"data": d, "savedAt": saved}}
            for i, d in self.layouts.items()
        ]
        (self.www / "rams-layouts.js").write_text(f"window.RAMS_LAYOUTS = {json.dumps(layouts)};\n")
        index = (self.www / "index.html").read_text()
        script = '<script src="main.js"></script>'
        assert script in index, "the viewer's index.html no longer loads main.js"
        host = '<script src="rams-layouts.js"></script>\n<script src="rams-main.js"></script>'
        (self.www / "rams.html").write_text(index.replace(script, host))

    @contextmanager
    def serve(self, files: dict[str, Path] | None = None) -> Iterator[str]:
        """Serve the viewer (and ``files`` under ``rec/``) on 127.0.0.1; yields the base URL."""
        self._write_host()
        rec = self.www / "rec"
        shutil.rmtree(rec, ignore_errors=True)
        rec.mkdir()
        for name, path in (files or {}).items():
            shutil.copyfile(path, rec / name)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        proc = subprocess.Popen(
            [sys.executable, str(self.tools / "serve.py"), str(self.www), str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        base = f"http://127.0.0.1:{port}"
        try:
            for _ in range(100):
                try:
                    urllib.request.urlopen(f"{base}/rams.html", timeout=1).close()
                    break
                except OSError:
                    time.sleep(0.1)
            yield base
        finally:
            proc.terminate()
            proc.wait(10)

    def open(
        self,
        base: str,
        params: dict[str, str],
        screenshot: Path,
        *,
        wait_for: tuple[str, ...] = (),
        clicks: tuple[str, ...] = (),
        settle_s: float = 2.0,
        timeout_s: float = 90.0,
    ) -> Page:
        """Load ``rams.html?params`` until every ``wait_for`` string is on the page (or ``timeout_s``)."""
        url = f"{base}/rams.html?{urllib.parse.urlencode(params)}"
        opts = {
            "url": url,
            "out": str(screenshot),
            "waitFor": list(wait_for),
            "clicks": list(clicks),
            "settleMs": int(settle_s * 1000),
            "timeoutMs": int(timeout_s * 1000),
        }
        env = {**os.environ, "NODE_PATH": str(self.root / "host" / "node_modules")}
        res = subprocess.run(
            ["node", str(PAGE_JS), json.dumps(opts)],
            capture_output=True,
            text=True,
            env=env,
            timeout=timeout_s + 120,
        )
        assert res.returncode == 0, f"page.js failed ({res.returncode}): {res.stderr[-2000:]}"
        out = json.loads(res.stdout.strip().splitlines()[-1])
        return Page(
            out["logs"],
            out["textBeforeClicks"],
            out["missing"],
            out["text"],
            out["panels"],
            screenshot,
            out["elapsedMs"] / 1000,
        )


def setup_viewer() -> Viewer:
    """The viewer, set up under .cache/foxglove-viewer (quick once done); skips or, under CI=true, fails."""
    root = assets_root()
    tools = root / "tools" / "foxglove-viewer" if root else None
    if tools is None or not (tools / "setup.sh").is_file():
        _unavailable("tools/foxglove-viewer not found in the shared assets (../shared or $RAMS_ASSETS)")
        raise AssertionError("unreachable")
    if shutil.which("npm") is None or shutil.which("node") is None:
        _unavailable("node and npm are needed (apt-get install nodejs npm)")
    res = subprocess.run(["bash", str(tools / "setup.sh"), str(CACHE)], capture_output=True, text=True, timeout=900)
    if res.returncode != 0:
        _unavailable(f"setup.sh failed ({res.returncode}): {(res.stderr or res.stdout)[-1500:]}")
    chromium = os.environ.get("CHROMIUM", "/usr/bin/chromium")
    if not Path(chromium).exists():
        _unavailable(f"no chromium at {chromium} (setup.sh installs it when run as root; or set CHROMIUM)")
    return Viewer(CACHE, tools)
