"""Frame sources behind one interface, built from a URI."""

from __future__ import annotations

from ..config import SourceConfig
from ..errors import SourceError
from .base import Capture, Frame, FrameSource
from .fallback import FallbackSource
from .folder import DirSource
from .gst import GstSource
from .opencv import FileSource, V4L2Source

__all__ = ["Capture", "Frame", "FrameSource", "DirSource", "FileSource", "GstSource",
           "V4L2Source", "open_source"]


def open_source(uri: str, cfg: SourceConfig | None = None) -> FrameSource:
    """Build (not open) the source for ``uri`` (v4l2://, gst:, file:, dir:, rtsp://),
    falling back to ``cfg.fallback_uris`` in order when it cannot be opened."""
    cfg = cfg or SourceConfig()
    if cfg.fallback_uris:
        return FallbackSource([_single(u, cfg) for u in [uri, *cfg.fallback_uris]])
    return _single(uri, cfg)


def _single(uri: str, cfg: SourceConfig) -> FrameSource:
    if uri.startswith("v4l2://"):
        return V4L2Source(uri[len("v4l2://"):], width=cfg.width, height=cfg.height, fps=cfg.fps,
                          fourcc=cfg.fourcc)
    if uri.startswith("gst:"):
        return GstSource(uri[len("gst:"):])
    if uri.startswith(("rtsp://", "rtsps://")):
        return GstSource(f"uridecodebin uri={uri} ! videoconvert ! appsink")
    if uri.startswith("file:"):
        return FileSource(uri[len("file:"):], loop=cfg.loop, realtime=cfg.realtime, fps=cfg.fps)
    if uri.startswith("dir:"):
        return DirSource(uri[len("dir:"):], fps=cfg.dir_fps, loop=cfg.loop, realtime=cfg.realtime)
    raise SourceError(f"source.uri: unsupported source {uri!r} "
                      "(expected v4l2://, gst:, rtsp://, file: or dir:)")
