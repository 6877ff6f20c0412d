"""Start-up housekeeping of the recording directory, before the recorder opens.

Retention runs first, since after a full disk the recovery needs the space it
frees; then every leftover is recovered. Nothing here stops the daemon: a
leftover that cannot be recovered is logged and stays for a later start or
``rams recover``, and the recorder then opens (degraded if the disk is full).
"""

from __future__ import annotations

from pathlib import Path

import structlog

from ..config import RecordingConfig
from ..errors import RecordingError
from .dirlock import DirectoryLock
from .recover import RecoveryReport, leftovers, salvage
from .retention import age_limits, enforce_retention

log = structlog.get_logger(__name__)


def prepare_dir(cfg: RecordingConfig) -> list[RecoveryReport]:
    """Retention, then recovery of each leftover in ``cfg.dir``; logs and skips every failure."""
    directory = Path(cfg.dir)
    if not directory.is_dir():
        return []
    try:
        lock = DirectoryLock(directory).acquire()
    except RecordingError as exc:
        log.error("start-up recovery skipped", error=str(exc))
        return []
    try:
        try:
            result = enforce_retention(
                directory, cfg.budget_bytes, cfg.min_free_bytes, protect_s=cfg.protect_s, **age_limits(cfg)
            )
            for path, size in result.deleted:
                log.info("retention deleted recording", path=str(path), bytes=size)
        except OSError as exc:
            log.warning("retention failed", error=str(exc))
        reports = []
        for path in leftovers(directory):
            try:
                rep = salvage(path)
            except RecordingError as exc:
                log.error("leftover recording not recovered, it stays for later", path=str(path), error=str(exc))
                continue
            except Exception:  # a bug in recovery must not keep the appliance from recording
                log.exception("leftover recording not recovered, it stays for later", path=str(path))
                continue
            reports.append(rep)
            log.info(
                "recovered leftover recording",
                output=str(rep.output) if rep.output else None,
                messages=rep.messages,
                truncated=rep.truncated,
                kept=str(rep.kept) if rep.kept else None,
            )
        return reports
    finally:
        lock.release()
