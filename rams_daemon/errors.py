"""The exception hierarchy: every error RAMS raises on purpose derives from RamsError."""

from __future__ import annotations


class RamsError(Exception):
    """Root of all RAMS errors."""


class ConfigError(RamsError):
    """The configuration is invalid; ``problems`` lists every problem found."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} configuration problem(s):\n{lines}")


class ModelError(RamsError):
    """A detector model could not be loaded or run."""


class CalibrationError(RamsError):
    """Calibration could not produce thresholds."""


class TraceError(RamsError):
    """A pressure/detection trace file is malformed."""


class RecordingError(RamsError):
    """An MCAP recording could not be written or recovered."""


class RecordDirError(RecordingError):
    """The recording directory cannot hold new files (exit 73, EX_CANTCREAT)."""


class StatusError(RamsError):
    """The status file is unreadable or not what the daemon writes (exit 65, EX_DATAERR)."""


class RecordingLocked(RecordingError):
    """A recording directory is locked by a live writer (its advisory flock is held)."""


class RecordingIOError(RecordingError):
    """A recording could not be read or its replacement written: an error, never damage."""


class SourceError(RamsError):
    """A frame source could not be opened or read."""


class StopRequested(RamsError):
    """SIGTERM/SIGINT arrived during start-up: stop at once, nothing more is opened (exit 0)."""


class DataError(RamsError):
    """An input file is malformed (bad labels, not a RAMS recording): exit EX_DATAERR (65)."""


class NoInputError(RamsError):
    """An input file does not exist or cannot be read: exit EX_NOINPUT (66)."""


class OutputError(RamsError):
    """An output file or directory cannot be created: exit EX_CANTCREAT (73)."""
