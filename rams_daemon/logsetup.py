"""structlog set-up: JSON lines off a TTY (journald), readable console output on one."""

from __future__ import annotations

import json
import logging
import sys
import time
from typing import Any

import numpy as np
import structlog

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def json_default(obj: Any) -> Any:
    """Serialise numpy scalars and arrays as numbers; anything else as its str()."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "name") and hasattr(obj, "value"):  # enums (Tier)
        return obj.name
    return str(obj)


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
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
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
