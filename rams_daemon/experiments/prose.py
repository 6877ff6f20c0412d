"""The words of docs/results.md: blocks of templates/results.md.in, filled with measured numbers.

The prose sits in one file next to the placeholders of the numbers it describes,
so a sentence can be read and edited without reading the code that measures.
"""

from __future__ import annotations

import functools
import re
import string
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..report.render import md_table

TEMPLATE = Path(__file__).with_name("templates") / "results.md.in"
_MARKER = re.compile(r"^=== (\S+) ===\n", re.M)


@dataclass(frozen=True)
class Table:
    """A table an experiment measured; rendered by report/render where the template names it."""

    cols: Sequence[str]
    rows: Sequence[Sequence[object]]

    def __str__(self) -> str:
        return md_table(self.cols, self.rows)


@functools.cache
def blocks(path: Path = TEMPLATE) -> dict[str, string.Template]:
    """Each ``=== name ===`` block of the template file (text before the first is a comment)."""
    parts = _MARKER.split(path.read_text(encoding="utf-8"))
    return {name: string.Template(text.rstrip("\n")) for name, text in zip(parts[1::2], parts[2::2])}


def fill(name: str, **values: object) -> str:
    """Block ``name`` with its ``$placeholders`` replaced (every one must be given: KeyError)."""
    return blocks()[name].substitute({k: str(v) for k, v in values.items()})
