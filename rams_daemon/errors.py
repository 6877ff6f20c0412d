"""The exception hierarchy: every error RAMS raises on purpose derives from RamsError."""

from __future__ import annotations

from . import exitcodes


class RamsError(Exception):
    """Root of all RAMS errors; ``exit_code`` is the sysexits code a command ends with."""

    exit_code = exitcodes.EX_SOFTWARE


class UsageError(RamsError):
    """A command-line value that cannot work, found after parsing (e.g. too many workers): exit 64."""

    exit_code = exitcodes.EX_USAGE


class ConfigError(RamsError):
    """The configuration is invalid; ``problems`` lists every problem found."""

    exit_code = exitcodes.EX_CONFIG

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} configuration problem(s):\n{lines}")


class ModelError(RamsError):
    """A detector model could not be loaded or run."""

    exit_code = exitcodes.EX_CONFIG


class CalibrationError(RamsError):
    """Calibration could not produce thresholds."""


class TraceError(RamsError):
    """A pressure/detection trace file is malformed."""

    exit_code = exitcodes.EX_DATAERR


class RecordingError(RamsError):
    """An MCAP recording could not be written or recovered."""

    exit_code = exitcodes.EX_DATAERR


class RecordDirError(RecordingError):
    """The recording directory cannot hold new files (exit 73, EX_CANTCREAT)."""

    exit_code = exitcodes.EX_CANTCREAT


class StatusError(RamsError):
    """The status file is unreadable or not what the daemon writes (exit 65, EX_DATAERR)."""

    exit_code = exitcodes.EX_DATAERR


class RecordingLocked(RecordingError):
    """A recording directory is locked by a live writer (its advisory flock is held)."""

    exit_code = exitcodes.EX_TEMPFAIL


class RecordingIOError(RecordingError):
    """A recording could not be read or its replacement written: an error, never damage."""

    exit_code = exitcodes.EX_IOERR


class SourceError(RamsError):
    """A frame source could not be opened or read (for an offline tool: its input is bad data)."""

    exit_code = exitcodes.EX_DATAERR


class StopRequested(RamsError):
    """SIGTERM/SIGINT arrived during start-up: stop at once, nothing more is opened (exit 0)."""

    exit_code = exitcodes.EX_OK


class DataError(RamsError):
    """An input file is malformed (bad labels, not a RAMS recording): exit EX_DATAERR (65)."""

    exit_code = exitcodes.EX_DATAERR


class NoInputError(RamsError):
    """An input file does not exist or cannot be read: exit EX_NOINPUT (66)."""

    exit_code = exitcodes.EX_NOINPUT


class OutputError(RamsError):
    """An output file or directory cannot be created: exit EX_CANTCREAT (73)."""

    exit_code = exitcodes.EX_CANTCREAT


class UnavailableError(RamsError):
    """An optional part is not installed (matplotlib for --plots), or a service does not answer
    (a Dask scheduler): exit EX_UNAVAILABLE (69)."""

    exit_code = exitcodes.EX_UNAVAILABLE
