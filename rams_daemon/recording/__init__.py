"""Recording: MCAP channels and schemas, the rotating writer, retention, recovery."""

from .recover import RecoveryReport, leftovers, recover_dir, recover_file
from .startup import prepare_dir
from .writer import Recorder

__all__ = ["Recorder", "RecoveryReport", "leftovers", "prepare_dir", "recover_dir", "recover_file"]
