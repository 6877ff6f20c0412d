"""etc/rams.toml and docs/configuration.md, generated from the configuration's own key descriptions.

    python -m rams_daemon.config_doc --check | --write

Each key of config.py carries its meaning and unit beside its default and
range (``setting(..., doc=..., unit=...)``); this module writes them out as
the commented default file every install starts from and as the reference
page, adding each key's range and default from the schema itself, so the
documentation says what the validator checks. The tests run ``--check``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import textwrap
import typing
from collections.abc import Iterator
from dataclasses import Field
from pathlib import Path
from typing import Any, Literal

from .config import Config

REPO = Path(__file__).resolve().parent.parent
TOML_FILE = REPO / "etc" / "rams.toml"
MARKDOWN_FILE = REPO / "docs" / "configuration.md"
WIDTH = 79

TOML_HEAD = """\
# /etc/rams.toml: the complete RAMS configuration, with every default.
# Every key is optional: a missing key takes the default shown here.
# Relative paths resolve against this file's directory.
# Validate with:  rams check-config /etc/rams.toml   (exit 0 = valid and the tier models
# load, 78 = invalid or a model missing; --no-models checks the file alone)
# Generated from rams_daemon/config.py (python -m rams_daemon.config_doc --write);
# docs/configuration.md is the same as a reference page."""

MARKDOWN_HEAD = """\
# Configuration reference (generated)

Every key of `/etc/rams.toml` (or `$RAMS_CONFIG`, or `--config`), with its default, its range
and what it means. A file needs only the keys it changes; relative paths resolve against the
file's directory; `--set key.path=value` overrides one key for one run. `rams check-config
FILE` validates a file and names every problem by its key path. `etc/rams.toml` is the same
information as the complete default file. Both are generated from the key descriptions in
`rams_daemon/config.py` (`python -m rams_daemon.config_doc --write`), and the tests check
that they are current."""


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of a table, as documented: what a reader of the file needs."""

    name: str
    field: Field[Any]
    type: Any
    default: Any

    @property
    def doc(self) -> str:
        return str(self.field.metadata.get("doc", ""))

    @property
    def unit(self) -> str:
        return str(self.field.metadata.get("unit", ""))


@dataclasses.dataclass(frozen=True)
class Table:
    path: str  # "monitor", "models.nano"
    doc: str
    keys: list[Key]
    documented: bool  # False for a second table of a type already described (models.small)


def tables(cls: type = Config, value: Any = None, prefix: str = "", seen: set[type] | None = None) -> Iterator[Table]:
    """Every table under ``cls`` in file order: a table's own keys first, then its sub-tables."""
    seen = set() if seen is None else seen
    value = cls() if value is None else value
    hints = typing.get_type_hints(cls)
    keys, subs = [], []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            subs.append((tp, getattr(value, f.name), f"{prefix}{f.name}"))
        else:
            keys.append(Key(f.name, f, tp, getattr(value, f.name)))
    if prefix:
        yield Table(prefix.rstrip("."), _docstring(cls), keys, cls not in seen)
        seen.add(cls)
    for tp, sub, path in subs:
        yield from tables(tp, sub, path + ".", seen)


def _docstring(cls: type) -> str:
    own = cls.__dict__.get("__doc__") or ""
    return " ".join(own.split()) if not own.startswith(f"{cls.__name__}(") else ""  # not dataclass's own


def groups(keys: list[Key]) -> list[list[Key]]:
    """Keys with their followers: a key without a doc shares the one before it."""
    out: list[list[Key]] = []
    for k in keys:
        if k.doc or not out:
            out.append([k])
        else:
            out[-1].append(k)
    return out


def literal(value: Any) -> str:
    """A value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (str, list)):
        return json.dumps(value)
    return str(value)


def _number(x: float) -> str:
    return f"{x:g}"


def value_range(k: Key) -> str:
    """The range the validator enforces, in interval notation ("" when there is none)."""
    if typing.get_origin(k.type) is Literal:
        return ", ".join(json.dumps(c) for c in typing.get_args(k.type))
    meta = k.field.metadata
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return ""
    if hi is None:
        assert lo is not None
        return f"> {_number(lo)}" if meta.get("lo_open") else f">= {_number(lo)}"
    left = "(" if meta.get("lo_open") else "["
    return f"{left}{'-inf' if lo is None else _number(lo)}, {_number(hi)}]"


def _human(value: Any, unit: str) -> str:
    text = literal(value)
    if unit == "bytes" and isinstance(value, int) and value >= 1024:
        for size, name in ((2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB")):
            if value >= size and value % size == 0:
                return f"{text} ({value // size} {name})"
    return text


def _suffix(group: list[Key]) -> str:
    """Unit, range and default(s) of a group of keys, as sentences."""
    unit = group[0].unit
    parts = [f"Unit: {unit}."] if unit else []
    ranges = [value_range(k) for k in group if typing.get_origin(k.type) is not Literal]
    if ranges and all(ranges):
        shown = ranges[0] if len(set(ranges)) == 1 else " / ".join(ranges)
        parts.append(f"Range{'s' if len(set(ranges)) > 1 else ''} {shown.replace(', ', ',' + KEEP)}.")
    defaults = [_human(k.default, unit) for k in group]
    parts.append(f"Default {defaults[0]}." if len(group) == 1 else f"Defaults {' / '.join(defaults)}.")
    return " ".join(parts)


KEEP = "\u00a0"  # a space the comment is not wrapped at (inside "[0, 1]")


def _comment(text: str) -> list[str]:
    wrapped = textwrap.wrap(text, WIDTH - 2, break_long_words=False, break_on_hyphens=False)
    return ["# " + line.replace(KEEP, " ") for line in wrapped]


def render_toml() -> str:
    lines = [TOML_HEAD]
    for t in tables():
        lines.append("")
        if t.documented and t.doc:
            lines += _comment(t.doc)
        lines.append(f"[{t.path}]")
        for group in groups(t.keys):
            if t.documented:
                lines += _comment(f"{group[0].doc} {_suffix(group)}")
            lines += [f"{k.name} = {literal(k.default)}" for k in group]
    return "\n".join(lines) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_markdown() -> str:
    out = [MARKDOWN_HEAD]
    described: dict[str, str] = {}
    for t in tables():
        out += ["", f"## `[{t.path}]`", ""]
        if not t.documented:
            first = next(p for p, d in described.items() if d == t.doc)
            out.append(f"The same keys as `[{first}]`, with this tier's defaults:")
            out += ["", "| key | default |", "|---|---|"]
            out += [f"| `{k.name}` | `{_cell(literal(k.default))}` |" for k in t.keys]
            continue
        described[t.path] = t.doc
        if t.doc:
            out += [t.doc, ""]
        out += ["| key | default | range | unit | meaning |", "|---|---|---|---|---|"]
        for group in groups(t.keys):
            for i, k in enumerate(group):
                meaning = k.doc if i == 0 else f"See `{group[0].name}`."
                rng = value_range(k)
                out.append(
                    f"| `{k.name}` | `{_cell(_human(k.default, group[0].unit))}` | {_cell(rng) or '-'} "
                    f"| {group[0].unit or '-'} "
                    f"| {_cell(meaning)} |"
                )
    return "\n".join(out) + "\n"


def stale() -> list[Path]:
    """The generated files that do not match the schema."""
    return [path for path, text in ((TOML_FILE, render_toml()), (MARKDOWN_FILE, render_markdown()))
            if not path.exists() or path.read_text() != text]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rams_daemon.config_doc", description=__doc__.split("\n\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="exit 1 when a generated file is not current")
    mode.add_argument("--write", action="store_true", help="write etc/rams.toml and docs/configuration.md")
    args = ap.parse_args(argv)
    if args.write:
        TOML_FILE.write_text(render_toml())
        MARKDOWN_FILE.write_text(render_markdown())
        return 0
    old = stale()
    for path in old:
        print(f"{path}: not what config.py describes; run python -m rams_daemon.config_doc --write", file=sys.stderr)
    return 1 if old else 0


if __name__ == "__main__":
    sys.exit(main())
