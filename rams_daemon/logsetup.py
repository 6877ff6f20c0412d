"""structlog set-up: JSON lines off a TTY (journald), readable console output on one.

To the journal each line starts with its syslog priority (``<4>`` for a
warning), so journald files it at that level instead of all at ``info``.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from typing import Any

import structlog

from . import redact
from .jsonable import json_default

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}

# syslog(3) priorities by log method: journald files a line prefixed "<N>" at priority N
_PRIORITIES = {"critical": 2, "exception": 3, "error": 3, "warning": 4, "warn": 4, "info": 6, "debug": 7}


def to_journal(stream: Any, environ: Any = None) -> bool:
    """True when ``stream`` is the journal's stdout stream: systemd sets ``JOURNAL_STREAM`` to its
    ``device:inode`` (a stream redirected elsewhere, e.g. to a file by a test, keeps the variable)."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    try:
        st = os.fstat(stream.fileno())
    except (AttributeError, OSError, ValueError):
        return False
    return value == f"{st.st_dev}:{st.st_ino}"


def with_priority(renderer: Any) -> Any:
    """``renderer`` whose lines start with the journal's ``<N>`` priority prefix (systemd's
    ``SyslogLevelPrefix=yes``, the default), so ``journalctl -p warning`` finds the warnings."""

    def render(logger: Any, method: str, event_dict: dict[str, Any]) -> str:
        return f"<{_PRIORITIES.get(method, 6)}>{renderer(logger, method, event_dict)}"

    return render


def configure(level: str = "info", fmt: str = "auto", stream: Any = None) -> None:
    """Configure structlog for the process; ``fmt`` is auto, json or console."""
    stream = stream or sys.stderr
    if fmt == "auto":
        fmt = "console" if getattr(stream, "isatty", lambda: False)() else "json"
    renderer: Any
    if fmt == "json":
        renderer = structlog.processors.JSONRenderer(serializer=json.dumps, default=json_default)
    else:
        renderer = structlog.dev.ConsoleRenderer(colors=False)
    if to_journal(stream):
        renderer = with_priority(renderer)
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            redact.structlog_processor,  # after the traceback is text: its messages may hold a URI
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(_LEVELS[level]),
        logger_factory=structlog.PrintLoggerFactory(stream),
        cache_logger_on_first_use=False,
    )


class LogThrottle:
    """Lets one line through every ``every_s`` and counts the ones held back.

    A fault that repeats per frame (an unreadable image in a looping folder)
    must not flood the journal: the first occurrence is logged at once, the
    rest at most every ``every_s`` with the number that was not logged.
    """

    def __init__(self, every_s: float = 10.0, clock: Any = time.monotonic):
        self.every_s = every_s
        self.clock = clock
        self._last = -float("inf")
        self._held = 0

    def allow(self) -> int | None:
        """The number held back since the last line if this one may be logged, else None."""
        now = self.clock()
        if now - self._last < self.every_s:
            self._held += 1
            return None
        held, self._last, self._held = self._held, now, 0
        return held
