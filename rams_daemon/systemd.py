"""sd_notify: READY, STATUS, EXTEND_TIMEOUT_USEC, WATCHDOG and STOPPING.

Without ``NOTIFY_SOCKET`` every call is a silent no-op.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import sdnotify


class Notifier:
    def __init__(
        self,
        environ: dict[str, str] | None = None,
        send: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        env = os.environ if environ is None else environ
        self.enabled = bool(env.get("NOTIFY_SOCKET")) or send is not None
        if send is None and self.enabled:
            notifier = sdnotify.SystemdNotifier()
            send = notifier.notify
        self._send = send or (lambda _msg: None)
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        wd_for_us = pid is None or pid == str(os.getpid())
        self.watchdog_interval_s: float | None = (
            int(usec) / 2e6 if usec and usec.isdigit() and int(usec) > 0 and wd_for_us else None
        )
        self.clock = clock
        self._last_ping = -1e18

    def _notify(self, msg: str) -> None:
        if self.enabled:
            self._send(msg)

    def ready(self) -> None:
        self._notify("READY=1")

    def status(self, text: str) -> None:
        self._notify(f"STATUS={text}")

    def extend_timeout(self, seconds: float) -> None:
        self._notify(f"EXTEND_TIMEOUT_USEC={int(seconds * 1e6)}")

    def stopping(self) -> None:
        self._notify("STOPPING=1")

    def reloading(self) -> None:
        self._notify("RELOADING=1")

    def watchdog(self) -> bool:
        """Ping if half the watchdog interval has passed since the last ping; True if sent."""
        if self.watchdog_interval_s is None:
            return False
        now = self.clock()
        if now - self._last_ping < self.watchdog_interval_s:
            return False
        self._last_ping = now
        self._notify("WATCHDOG=1")
        return True
