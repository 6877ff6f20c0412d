"""A small IoU tracker over VRU boxes (frame pixels), shared across tiers."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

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
        """Associate this frame's VRU boxes; returns each box's track (matched or new), in box order."""
        self.prune(t)
        pairs = sorted(
            ((iou(b, tr.box), i, j) for i, b in enumerate(boxes) for j, tr in enumerate(self.tracks)), reverse=True
        )
        assigned: dict[int, Track] = {}
        used_t: set[int] = set()
        for v, i, j in pairs:
            if v < self.iou_threshold:
                break
            if i in assigned or j in used_t:
                continue
            used_t.add(j)
            tr = assigned[i] = self.tracks[j]
            tr.box, tr.last_seen = boxes[i], t
            tr.areas.append(area(boxes[i]))
        for i, b in enumerate(boxes):
            if i not in assigned:
                tr = assigned[i] = Track(self._next_id, b, t, t)
                tr.areas.append(area(b))
                self._next_id += 1
                self.tracks.append(tr)
        return [assigned[i] for i in range(len(boxes))]

    def prune(self, t: float) -> None:
        self.tracks = [tr for tr in self.tracks if t - tr.last_seen <= self.window_s + 1e-9]

    def alive(self, t: float) -> list[Track]:
        return [tr for tr in self.tracks if t - tr.last_seen <= self.window_s + 1e-9]
