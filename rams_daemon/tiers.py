"""The ordered detector tiers."""

from __future__ import annotations

import enum


class Tier(enum.IntEnum):
    """Detector tiers, ordered by cost: NANO < SMALL < MEDIUM."""

    NANO = 0
    SMALL = 1
    MEDIUM = 2

    @property
    def key(self) -> str:
        """The tier's table name in ``[models]`` (``nano``, ``small``, ``medium``)."""
        return self.name.lower()

    @classmethod
    def parse(cls, text: str) -> Tier:
        """Tier from its name, case-insensitive (``"nano"``, ``"MEDIUM"``)."""
        try:
            return cls[text.strip().upper()]
        except KeyError:
            raise ValueError(f"unknown tier {text!r} (expected one of {', '.join(t.name for t in cls)})") from None
