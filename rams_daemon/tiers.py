"""The ordered detector tiers, their names as the configuration and the recordings spell them, and why
the controller switches between them."""

from __future__ import annotations

import enum
from typing import Literal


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


# The tier names as a type (configuration keys, recorded messages): the same names as Tier's
# members, in the same order (tests/test_vocab.py checks it).
TierName = Literal["NANO", "SMALL", "MEDIUM"]
TIER_NAMES: tuple[str, ...] = tuple(t.name for t in Tier)  # cheapest first

# Why the controller switched tiers (``TierSwitch.reason``, ``/rams/tier_switch``).
SwitchReason = Literal[
    "start", "pressure", "vru-lock", "stall", "stall-recovered", "probe", "deadline", "deadline-retry"
]
