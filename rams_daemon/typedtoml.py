"""Plain TOML data validated into frozen dataclasses, every problem named by its key path.

The generic half of the configuration (config.py is the schema): a key is a
dataclass field made by :func:`setting` (its default, range, meaning and
unit), a table a nested dataclass made by :func:`table`; :func:`build` checks
types and ranges, collects every problem instead of stopping at the first,
and resolves path keys against the file's directory. Reading refuses what is
not a small regular file (a FIFO, /dev/urandom) and turns every parser failure
into a ConfigError naming the file. The state files other modules read back
(calibration, tier accuracy) go through the same checks.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import stat
import sys
import typing
from collections.abc import Mapping, Sequence
from dataclasses import field
from pathlib import Path
from typing import Any, Literal

from .errors import ConfigError
from .filekind import file_kind

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

MAX_FILE_BYTES = 1024 * 1024  # a configuration is a few KiB; more is a mistake (or /dev/urandom)
MAX_DEPTH = 16  # tables and arrays; the deepest key is 3 tables down
INT64 = (-(2**63), 2**63 - 1)  # TOML integers are 64-bit; larger ones must be refused


def setting(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    path: bool = False,
    why: str = "",
    doc: str = "",
    unit: str = "",
) -> Any:
    """A key: its default, an optional range (``why``: the reason for it, told with a value
    outside it), a 'resolve as path' flag, and what it means (``doc``, in ``unit``).

    ``doc`` is the key's documentation: etc/rams.toml and docs/configuration.md are generated
    from it (config_doc.py), with the range and the default added from the other arguments. A
    key without ``doc`` shares the one of the key before it (``w_m`` after ``w_c``).
    """
    meta = {"lo": lo, "hi": hi, "lo_open": lo_open, "path": path, "why": why, "doc": doc, "unit": unit}
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        # a copy per instance: one shared list would let any config change every other one
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


def table(cls: type) -> Any:
    """A sub-table: its dataclass, built with its own defaults."""
    return field(default_factory=cls, metadata={})


_TYPE_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}
_PLURALS = {int: "integers", float: "numbers", bool: "booleans", str: "strings"}


def show(value: Any, limit: int = 60) -> str:
    """``repr`` cut to ``limit`` characters, so a 1 MiB value makes a one-line message."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"<an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_scalar(value: Any, tp: Any, key: str, problems: list[str]) -> Any:
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if not isinstance(value, str) or value not in choices:
            problems.append(f"{key}: expected one of {', '.join(map(repr, choices))}, got {show(value)}")
            return None
        return value
    if origin is list:
        (item,) = typing.get_args(tp)
        if not isinstance(value, list) or not all(isinstance(v, item) for v in value):
            problems.append(f"{key}: expected a list of {_PLURALS[item]}, got {show(value)}")
            return None
        if any("\0" in v for v in value):
            problems.append(f"{key}: an item contains a NUL character")
            return None
        return list(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append(f"{key}: expected a number, got {type(value).__name__} {show(value)}")
            return None
        if isinstance(value, int) and not INT64[0] <= value <= INT64[1]:
            problems.append(f"{key}: {show(value)} is too large (beyond the 64-bit integer range)")
            return None
        if not math.isfinite(value):
            problems.append(f"{key}: expected a finite number, got {value!r}")
            return None
        return float(value)
    if tp is int and isinstance(value, bool) or not isinstance(value, tp):
        problems.append(f"{key}: expected {_TYPE_NAMES[tp]}, got {type(value).__name__} {show(value)}")
        return None
    if tp is int and not INT64[0] <= value <= INT64[1]:
        problems.append(f"{key}: {show(value)} is too large (beyond the 64-bit integer range)")
        return None
    if tp is str and "\0" in value:
        problems.append(f"{key}: contains a NUL character: {show(value)}")
        return None
    return value


def _check_range(value: Any, meta: Mapping[str, Any], key: str, problems: list[str]) -> bool:
    lo, hi = meta.get("lo"), meta.get("hi")
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return True
    too_low = lo is not None and (value <= lo if meta.get("lo_open") else value < lo)
    too_high = hi is not None and value > hi
    if too_low or too_high:
        left = "(" if meta.get("lo_open") else "["
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        why = f": {meta['why']}" if meta.get("why") else ""
        problems.append(f"{key}: {show(value)} is out of range, expected a value in {left}{lo_s}, {hi_s}]{why}")
        return False
    return True


def check_value(
    value: Any, tp: Any, key: str, problems: list[str], *, lo: float | None = None, hi: float | None = None
) -> Any:
    """Validate one value read back from a file (state file, recording) by the config's rules.

    Returns the checked value, or None after appending the problem to ``problems``.
    """
    checked = _check_scalar(value, tp, key, problems)
    if checked is None or not _check_range(checked, {"lo": lo, "hi": hi}, key, problems):
        return None
    return checked


def build(
    cls: type,
    data: Any,
    prefix: str,
    base_dir: Path | None,
    problems: list[str],
    base: Any = None,
    removed: Mapping[str, str] | None = None,
) -> Any:
    """Validate ``data`` into ``cls``; keys it lacks keep their values from ``base``.

    ``base`` is the parent's default for this table (so ``[models.nano]`` with
    only ``path`` keeps NANO's own ``input_size``), else ``cls()``.
    """
    base = cls() if base is None else base
    removed = removed or {}
    if not isinstance(data, dict):
        problems.append(f"{prefix.rstrip('.') or '<root>'}: expected a table, got {type(data).__name__}")
        return base
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if prefix + key in removed:
            problems.append(f"{prefix}{key}: {removed[prefix + key]}")
        elif key not in fields:
            problems.append(f"{prefix}{repr(key)[1:-1][:60]}: unknown key (valid keys: {', '.join(fields)})")
    kwargs: dict[str, Any] = {}
    for name, fld in fields.items():
        if name not in data:
            continue
        key, tp, value = prefix + name, hints[name], data[name]
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            kwargs[name] = build(tp, value, key + ".", base_dir, problems, getattr(base, name), removed)
            continue
        checked = _check_scalar(value, tp, key, problems)
        if checked is None or not _check_range(checked, fld.metadata, key, problems):
            continue
        if fld.metadata.get("path") and checked and base_dir is not None:
            checked = (
                str((base_dir / os.path.expanduser(checked)).resolve())
                if not os.path.isabs(os.path.expanduser(checked))
                else os.path.expanduser(checked)
            )
        kwargs[name] = checked
    return dataclasses.replace(base, **kwargs)


def depth(data: Any) -> int:
    """Nesting depth of tables and arrays, without recursion (a crafted file nests thousands)."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, depth + 1)
            if deepest > MAX_DEPTH:
                break
            stack.extend((v, depth + 1) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``key.path=value``; the value is read as TOML, else taken as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", [f"{text!r}: expected key.path=value"])
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except (ValueError, RecursionError):  # not TOML (or absurd TOML): take it as a string
        value = raw.strip()
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``key.path=value`` override set."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError("--set", [f"{'.'.join(parts)}: {part!r} is not a table"])
            node = nxt
        node[parts[-1]] = value
    return out


def read_small_file(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a configuration or state file, refusing what is not a small regular file.

    Opened non-blocking so a FIFO cannot hang the reader; a device, a directory or
    a file over MAX_FILE_BYTES is refused instead of read forever (/dev/urandom).
    /dev/null reads as empty (the usual "no configuration").
    """
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except FileNotFoundError:
        raise ConfigError(source, ["file not found"]) from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL in the path
        raise ConfigError(source, [f"cannot read: {getattr(exc, 'strerror', None) or exc}"]) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISCHR(st.st_mode) and os.path.exists(os.devnull) and st.st_rdev == os.stat(os.devnull).st_rdev:
            return b""
        if not stat.S_ISREG(st.st_mode):
            kind = file_kind(st.st_mode)
            raise ConfigError(source, [f"is {kind}, not a regular file"])
        with os.fdopen(os.dup(fd), "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(source, [f"cannot read: {exc.strerror}"]) from None
    finally:
        os.close(fd)
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(source, [f"larger than {MAX_FILE_BYTES // 1024} KiB; a configuration file is a few KiB"])
    return raw


def parse_toml(raw: bytes, source: str) -> dict[str, Any]:
    """TOML to plain data; every parser failure (bad UTF-8, syntax, a 5,000-digit
    integer, thousands of nested brackets) becomes a ConfigError naming the file."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, [f"not valid UTF-8 (byte {exc.start})"]) from None
    try:
        data: dict[str, Any] = tomllib.loads(text)
        return data
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [f"not valid TOML: {exc}"]) from None
    except ValueError as exc:  # e.g. int() refusing more than 4300 digits
        raise ConfigError(source, [f"not valid TOML: {str(exc)[:120]}"]) from None
    except RecursionError:
        raise ConfigError(source, ["not valid TOML: nested too deeply"]) from None
