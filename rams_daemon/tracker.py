"""A small IoU tracker over VRU boxes (frame pixels), shared across tiers."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Sequence

from .boxes import area, iou


@dataclass
class Track:
    id: int
    box: tuple[float, float, float, float]
    first_seen: float
    last_seen: float
    areas: deque = field(default_factory=lambda: deque(maxlen=5))  # recent box areas

    @property
    def largest_recent_area(self) -> float:
        return max(self.areas) if self.areas else 0.0


class VruTracker:
    """Greedy IoU association; a track dies ``window_s`` after its last match."""

    def __init__(self, iou_threshold: float = 0.3, window_s: float = 0.5):
        self.iou_threshold, self.window_s = iou_threshold, window_s
        self.tracks: list[Track] = []
        self._next_id = 1

    def update(self, boxes: Sequence[tuple[float, float, float, float]], t: float) -> list[Track]:
        """Associate this frame's VRU boxes; returns the tracks they matched or started."""
        self.prune(t)
        pairs = sorted(((iou(b, tr.box), i, j) for i, b in enumerate(boxes) for j, tr in enumerate(self.tracks)),
                       reverse=True)
        used_b: set[int] = set()
        used_t: set[int] = set()
        touched = []
        for v, i, j in pairs:
            if v < self.iou_threshold:
                break
            if i in used_b or j in used_t:
                continue
            used_b.add(i)
            used_t.add(j)
            tr = self.tracks[j]
            tr.box, tr.last_seen = boxes[i], t
            tr.areas.append(area(boxes[i]))
            touched.append(tr)
        for i, b in enumerate(boxes):
            if i not in used_b:
                tr = Track(self._next_id, b, t, t)
                tr.areas.append(area(b))
                self._next_id += 1
                self.tracks.append(tr)
                touched.append(tr)
        return touched

    def prune(self, t: float) -> None:
        self.tracks = [tr for tr in self.tracks if t - tr.last_seen <= self.window_s + 1e-9]

    def alive(self, t: float) -> list[Track]:
        return [tr for tr in self.tracks if t - tr.last_seen <= self.window_s + 1e-9]
