"""Recording: MCAP channels and schemas, the rotating writer, retention, recovery."""

from .recover import RecoveryReport, recover_dir, recover_file
from .writer import Recorder

__all__ = ["Recorder", "RecoveryReport", "recover_dir", "recover_file"]
