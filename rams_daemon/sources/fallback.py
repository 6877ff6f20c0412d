"""A source that opens the first of several URIs that works (CSI camera, then USB)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import structlog

from ..errors import SourceError
from .base import FrameSource, describe

log = structlog.get_logger(__name__)


class FallbackSource:
    def __init__(self, sources: Sequence[FrameSource]):
        self.sources = list(sources)
        self.current: FrameSource = self.sources[0]

    @property
    def uri(self) -> str:
        return self.current.uri

    @property
    def finite(self) -> bool:
        return self.current.finite

    @property
    def lossless(self) -> bool:
        return self.current.lossless

    @property
    def frame_interval_s(self) -> float | None:
        return getattr(self.current, "frame_interval_s", None)

    def open(self) -> None:
        errors = []
        for src in self.sources:
            try:
                src.open()
            except Exception as exc:  # any failure to open means: try the next one
                errors.append(describe(exc))
                continue
            if src is not self.sources[0]:
                log.warning("using fallback source", uri=src.uri, primary_error=errors[0])
            self.current = src
            return
        raise SourceError("; ".join(errors))

    def read(self) -> np.ndarray | None:
        return self.current.read()

    def close(self) -> None:
        self.current.close()
