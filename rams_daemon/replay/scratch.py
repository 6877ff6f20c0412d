"""What a failed single-file replay leaves: nothing hidden, and nothing worth keeping deleted.

``rams replay --out RUN.mcap`` writes into a hidden ``.rams-replay-*`` folder
next to RUN.mcap and renames the closed file into place at the end. When the
replay fails (bad input mid-way, Ctrl-C, a recording that cannot be closed)
the folder goes; the frames replayed so far, a valid closed MCAP, are moved to
``RUN.partial.mcap`` (never over an existing file: then the folder is kept and
its path logged). A file the recorder could not close is still ``.active``:
it is recovered (recording/recover.py) into that partial first.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import structlog

log = structlog.get_logger(__name__)


def partial_path(out: Path) -> Path:
    return out.with_name(f"{out.stem}.partial{out.suffix}")


def discard_scratch(scratch: Path | None, final: Path | None, frames: int, out: Path) -> None:
    """After a failed replay: remove ``scratch``, first moving a recording of ``frames`` > 0 out."""
    if scratch is None:
        return
    if frames > 0:
        kept = final if final is not None and final.is_file() else _recovered(scratch)
        target = partial_path(out)
        if kept is None or target.exists() or target.is_symlink():
            log.warning("replay failed; what was replayed is kept", frames=frames, path=str(scratch))
            return
        try:
            os.rename(kept, target)
        except OSError as exc:
            log.warning(
                "replay failed; what was replayed is kept",
                frames=frames,
                path=str(kept),
                error=exc.strerror or str(exc),
            )
            return
        log.warning("replay failed; the frames replayed so far are in", frames=frames, path=str(target))
    shutil.rmtree(scratch, ignore_errors=True)


def _recovered(scratch: Path) -> Path | None:
    """The recording of a scratch folder whose file could not be closed, recovered from its ``.active``."""
    from ..errors import RecordingError
    from ..recording.recover import leftovers, recover_dir

    try:
        reports = recover_dir(scratch) if leftovers(scratch) else []
    except RecordingError as exc:
        log.warning("replay failed; its recording could not be recovered", path=str(scratch), error=str(exc))
        return None
    return next((r.output for r in reports if r.output is not None), None)
