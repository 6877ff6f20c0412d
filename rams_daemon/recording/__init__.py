"""Recording: MCAP channels and schemas, the rotating writer, retention, recovery, the reader.

The names below are imported when first used, so a tool that only reads
recordings (report, info, a Dask worker) does not pay for the writer's start-up.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .read import RecordingReader as RecordingReader
    from .recover import RecoveryReport as RecoveryReport
    from .recover import leftovers as leftovers
    from .recover import recover_dir as recover_dir
    from .recover import recover_file as recover_file
    from .startup import prepare_dir as prepare_dir
    from .writer import Recorder as Recorder

_WHERE = {
    "Recorder": "writer",
    "RecordingReader": "read",
    "RecoveryReport": "recover",
    "leftovers": "recover",
    "recover_dir": "recover",
    "recover_file": "recover",
    "prepare_dir": "startup",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
