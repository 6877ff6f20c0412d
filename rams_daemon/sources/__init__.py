"""Frame sources behind one interface, built from a URI."""

from __future__ import annotations

from collections.abc import Callable

from ..config import SOURCE_SCHEMES, SourceConfig
from ..errors import SourceError
from .base import Capture, Frame, FrameSource
from .credentials import read_credentials, with_credentials
from .fallback import FallbackSource
from .folder import DirSource
from .gst import GstSource
from .opencv import FileSource, V4L2Source

__all__ = [
    "Capture",
    "Frame",
    "FrameSource",
    "DirSource",
    "FileSource",
    "GstSource",
    "V4L2Source",
    "SCHEMES",
    "open_source",
]

# URI scheme -> factory(rest of the URI, source config); the scheme names are the configuration's,
# which validates URIs before any source is built.
V4L2, GST, RTSP, RTSPS, FILE, DIR = SOURCE_SCHEMES
SourceFactory = Callable[[str, SourceConfig], FrameSource]
SCHEMES: dict[str, SourceFactory] = {
    V4L2: lambda dev, cfg: V4L2Source(dev, width=cfg.width, height=cfg.height, fps=cfg.fps, fourcc=cfg.fourcc),
    GST: lambda pipeline, cfg: GstSource(pipeline),
    RTSP: lambda rest, cfg: GstSource(f"uridecodebin uri={RTSP}{rest} ! videoconvert ! appsink"),
    RTSPS: lambda rest, cfg: GstSource(f"uridecodebin uri={RTSPS}{rest} ! videoconvert ! appsink"),
    FILE: lambda path, cfg: FileSource(path, loop=cfg.loop, realtime=cfg.realtime, fps=cfg.fps),
    DIR: lambda path, cfg: DirSource(path, fps=cfg.dir_fps, loop=cfg.loop, realtime=cfg.realtime),
}


def open_source(uri: str, cfg: SourceConfig | None = None) -> FrameSource:
    """Build (not open) the source for ``uri`` (v4l2://, gst:, file:, dir:, rtsp://),
    falling back to ``cfg.fallback_uris`` in order when it cannot be opened; RTSP URIs
    without userinfo get ``source.credentials_file``'s."""
    cfg = cfg or SourceConfig()
    uris = [uri, *cfg.fallback_uris]
    if cfg.credentials_file:  # the secret joins the URIs here only, never the configuration
        userinfo = read_credentials(cfg.credentials_file)
        uris = [with_credentials(u, userinfo) for u in uris]
    if cfg.fallback_uris:
        return FallbackSource([_single(u, cfg) for u in uris])
    return _single(uris[0], cfg)


def _single(uri: str, cfg: SourceConfig) -> FrameSource:
    scheme = next((s for s in SCHEMES if uri.startswith(s)), None)
    if scheme is None:
        raise SourceError(f"source.uri: unsupported source {uri!r} (expected {', '.join(SCHEMES)})")
    return SCHEMES[scheme](uri[len(scheme) :], cfg)
