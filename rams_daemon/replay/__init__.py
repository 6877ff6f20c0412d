"""Offline replay: KITTI layouts, rosbags and RAMS recordings through the real controller."""

from .frames import GTObject, ReplayFrame
from .runner import FORMATS, ReplaySummary, detect_format, format_summary, open_input, replay

__all__ = [
    "FORMATS",
    "GTObject",
    "ReplayFrame",
    "ReplaySummary",
    "detect_format",
    "format_summary",
    "open_input",
    "replay",
]
