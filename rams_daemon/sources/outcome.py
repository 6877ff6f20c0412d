"""What the source means for the process: a missing input before start-up, the exit code at the end.

A finite input (``file:``, ``dir:``) that is not there, or that yields no
frame, will not heal by restarting: it is a clear error with a sysexits code
the unit does not restart on (65, 66). A live source (camera, pipeline,
stream) that failed for good exits 69 (EX_UNAVAILABLE) so ``Restart=on-failure``
retries it.
"""

from __future__ import annotations

import os

import structlog

from ..config import SourceConfig
from ..errors import NoInputError
from ..exitcodes import EX_DATAERR, EX_OK, EX_TEMPFAIL, EX_UNAVAILABLE
from .base import Capture

log = structlog.get_logger(__name__)

FINITE_SCHEMES = ("file:", "dir:")
EX_SOURCE_FAILED = EX_UNAVAILABLE  # a live source used up source.reconnect_attempts: restart (69)


def missing_path(uri: str) -> str | None:
    """The path of a ``file:``/``dir:`` URI when it does not exist, else None."""
    if not uri.startswith(FINITE_SCHEMES):
        return None
    path = uri.split(":", 1)[1]
    return None if os.path.exists(path) else path


def check_inputs(cfg: SourceConfig) -> None:
    """NoInputError (exit 66) when no URI of the chain can work because each is a missing path.

    Run before calibration and model loading, so the mistake costs a second,
    not a start-up, and READY is never sent.
    """
    uris = [cfg.uri, *cfg.fallback_uris]
    missing = [(uri, missing_path(uri)) for uri in uris]
    if all(path is not None for _uri, path in missing):
        keys = ["source.uri"] + [f"source.fallback_uris[{i}]" for i in range(len(cfg.fallback_uris))]
        raise NoInputError(
            "; ".join(f"{key} {uri}: no such file or directory" for key, (uri, _p) in zip(keys, missing))
        )


def exit_code(capture: Capture, frames: int, *, stopped: bool) -> int:
    """The exit code of a run that processed ``frames`` and ended (``stopped``: by a signal)."""
    uri = capture.source.uri
    if capture.ended.is_set() and capture.state == "failed":
        if capture.source.finite and frames == 0:
            log.error("source yielded no frame", uri=uri, read_errors=capture.read_errors)
            return EX_DATAERR
        log.error("source failed for good", uri=uri, state=capture.state)
        return EX_SOURCE_FAILED
    if capture.ended.is_set():
        log.info("source ended", uri=uri)
        if frames == 0:  # an empty video, a folder of files none of which decodes
            log.error("source yielded no frame", uri=uri, read_errors=capture.read_errors)
            return EX_DATAERR
        return EX_OK
    if frames == 0 and not stopped:  # --duration / --max-frames reached while waiting for a camera
        log.error("no frame from the source before the run ended", uri=uri, state=capture.state)
        return EX_TEMPFAIL
    return EX_OK
