"""What a reader found wrong in a recording, and what it does about it.

A damaged chunk (its CRC fails, it does not decompress or parse) is skipped,
counted and named by its byte offset; reading goes on at the next chunk that
verifies, because every chunk the recorder writes carries the Channel records
of its channels. Damage that loses no message (the data section's or the
summary's CRC, the footer) is named too, so a changed file is never passed on
as healthy. A reader takes a policy: ``"skip"`` (note it, go on), ``"raise"``
(RecordingDamaged at the first damage, after every message before it), or a
callback that gets each Damage and may raise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..errors import DataError


@dataclass(frozen=True)
class Damage:
    """One damaged place: its byte offset, what is wrong, and whether messages were skipped there."""

    offset: int
    reason: str
    chunk: bool = True  # a chunk (or a region that held one) was skipped: its messages are lost

    def __str__(self) -> str:
        return f"{self.reason} at byte {self.offset}"


class RecordingDamaged(DataError):
    """A recording is damaged (policy ``"raise"``); ``read`` messages came before the damage."""

    def __init__(self, path: Path, read: int, damage: Damage | str):
        self.path, self.read, self.damage = path, read, damage
        self.reason = str(damage)
        super().__init__(f"{path}: damaged after {read} messages ({self.reason})")


OnDamage = Literal["skip", "raise"] | Callable[[Damage], None]


def summary(damage: list[Damage]) -> str:
    """``2 damaged chunk(s) skipped (CRC mismatch at byte 21240, ...)`` or the non-losing damage."""
    chunks = [d for d in damage if d.chunk]
    other = [d for d in damage if not d.chunk]
    parts = []
    if chunks:
        parts.append(f"{len(chunks)} damaged chunk(s) skipped ({'; '.join(map(str, chunks))})")
    if other:
        parts.append("; ".join(map(str, other)))
    return "; ".join(parts)
