"""Seeded generator of damaged configuration files, shared by the fuzz test and its benchmark.

Each case is (name, file bytes, must_fail): the default ``etc/rams.toml`` with
its values, types or structure mutated, plus the pathological inputs that once
crashed the parser or the loader. ``must_fail`` marks cases that are invalid
whatever else the mutation did (NaN, inf, NUL, unknown key, ...).
"""

from __future__ import annotations

import copy
import random
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parent.parent
DEFAULT_FILE = REPO / "etc" / "rams.toml"


class Raw(str):
    """TOML text written verbatim (numbers Python cannot print, e.g. 5,000 digits)."""


# values that make any key invalid
BAD_VALUES: list[Any] = [
    float("nan"),
    float("inf"),
    float("-inf"),
    Raw("nan"),
    Raw("-nan"),
    Raw("+inf"),
    Raw("1" * 400 + ".0"),
    Raw("-" + "9" * 400 + ".5e10"),
    Raw("9" * 4000),
    Raw("-" + "9" * 4000),
    2**63,
    -(2**63) - 1,
    2**64,
    "a\x00b",
    "/var/lib/rams/\x00x",
]
# values that may or may not be valid depending on the key
ODD_VALUES: list[Any] = [
    0,
    -1,
    1,
    7,
    0.0,
    -0.0,
    1e308,
    -1e308,
    5e-324,
    1e-9,
    0.5,
    1.0,
    100000,
    True,
    False,
    "",
    " ",
    "x" * 5000,
    "auto",
    "none",
    "http://example.com/cam",
    "ftp://x",
    "v4l2://",
    "file:",
    "dir:/nonexistent",
    "gst:",
    "rtsp://h",
    "sysfs:",
    "psutil:",
    "MEDIUM",
    "safety2",
    "\u00e9\u4e2d",
    [],
    [1, "a"],
    ["CPUExecutionProvider"],
    [[1, 2], [3]],
    {},
    {"a": 1},
    {"hz": 10.0},
]


def _deep_list(depth: int) -> Raw:
    return Raw("[" * depth + "1" + "]" * depth)


def default_data(default_file: Path = DEFAULT_FILE) -> dict[str, Any]:
    return tomllib.loads(default_file.read_text())


# ---------------------------------------------------------------- TOML writer


def _key(k: str) -> str:
    if k and all(c.isascii() and (c.isalnum() or c in "-_") for c in k):
        return k
    return _string(k)


def _string(s: str) -> str:
    out = []
    for c in s:
        if c in '"\\':
            out.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _value(v: Any) -> str:
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """Top-level keys, each table written as one inline table (valid TOML for any nesting)."""
    return "".join(f"{_key(k)} = {_value(v)}\n" for k, v in data.items())


# ---------------------------------------------------------------- mutations


def _leaves(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    for k, v in data.items():
        if isinstance(v, dict) and v:
            yield from _leaves(v, prefix + (k,))
        else:
            yield prefix + (k,)


def _tables(data: dict[str, Any], prefix: tuple[str, ...] = ()) -> Iterator[tuple[str, ...]]:
    for k, v in data.items():
        if isinstance(v, dict):
            yield prefix + (k,)
            yield from _tables(v, prefix + (k,))


def _parent(data: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    node = data
    for part in path[:-1]:
        node = node[part]
    return node


def mutate(data: dict[str, Any], rng: random.Random) -> tuple[dict[str, Any], bool, str]:
    """One random mutation; returns (data, must_fail, description)."""
    leaves, tables = list(_leaves(data)), list(_tables(data))
    kind = rng.choice(
        ["bad", "odd", "odd", "scale", "swap", "delete", "unknown", "retable", "deep", "as-string", "uri"]
    )
    if kind in ("bad", "odd", "scale", "swap", "deep", "as-string"):
        path = rng.choice(leaves)
        parent, old = _parent(data, path), _parent(data, path)[path[-1]]
        if kind == "bad":
            new = rng.choice(BAD_VALUES)
        elif kind == "odd":
            new = rng.choice(ODD_VALUES)
        elif kind == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
            new = old * rng.choice([-1, 10, 1000, 10**12, 1e300]) + rng.choice([0, 1, -1])
        elif kind == "swap":
            other = rng.choice(leaves)
            new = copy.deepcopy(_parent(data, other)[other[-1]])
        elif kind == "deep":
            new = _deep_list(rng.choice([5, 50, 200]))
        else:
            new = str(old)
        parent[path[-1]] = new
        return data, kind == "bad", f"{kind} {'.'.join(path)} = {_value(new)[:40]}"
    if kind == "delete":
        path = rng.choice(leaves + tables)
        del _parent(data, path)[path[-1]]
        return data, False, f"delete {'.'.join(path)}"
    if kind == "unknown":
        path = rng.choice(tables + [()])
        node = data
        for part in path:
            node = node[part]
        node[rng.choice(["colour", "s-ref", "HZ", "x y", "\u00e9"])] = rng.choice(ODD_VALUES[:20])
        return data, True, f"unknown key in {'.'.join(path) or '<root>'}"
    if kind == "retable":
        path = rng.choice(tables)
        _parent(data, path)[path[-1]] = rng.choice([1, "table", [1, 2], True, 2.5])
        return data, True, f"table {'.'.join(path)} replaced by a scalar"
    # uri
    source = data.setdefault("source", {})
    source["uri"] = rng.choice(
        [
            "",
            "http://cam/stream",
            "ftp://x",
            "video0",
            "file",
            "gst",
            "dir:/tmp",
            "file:/x.avi",
            "rtsp://h/s",
            "v4l2:///dev/video9",
        ]
    )
    return (
        data,
        source["uri"] in ("", "http://cam/stream", "ftp://x", "video0", "file", "gst"),
        f"source.uri = {source['uri']!r}",
    )


def pathological(default_file: Path = DEFAULT_FILE) -> list[tuple[str, bytes, bool]]:
    """The inputs that killed the parser or loader in the adversarial run, and kin."""
    text = default_file.read_text()
    rng = random.Random(12)
    cases = [
        ("400-digit float", "[monitor]\nhz = " + "1" * 400 + ".0\n"),
        ("5000-digit integer", "[calibration]\nn_idle = " + "1" * 5000 + "\n"),
        ("4000-digit integer", "[source]\nreconnect_attempts = " + "1" * 4000 + "\n"),
        ("huge integer to a float key", "[recording]\nmax_file_s = " + "9" * 400 + "\n"),
        ("3000 nested [", "[monitor]\nhz = " + "[" * 3000 + "]" * 3000 + "\n"),
        ("3000 nested {", "x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n"),
        ("3000-deep table header", "[" + ".".join(["monitor"] * 3000) + "]\n"),
        ("NUL in a path", '[recording]\ndir = "/tmp/\\u0000rams"\n'),
        ("NUL in a string", '[policy]\nname = "safety2\\u0000"\n'),
        ("NUL in a key", '[monitor]\n"hz\\u0000" = 10.0\n'),
        ("raw NUL byte", "[monitor]\nhz = 10.0\x00\n"),
        ("nan", "[monitor]\nhz = nan\n"),
        ("inf", "[recording]\nflush_interval_s = inf\n"),
        ("empty uri", '[source]\nuri = ""\n'),
        ("http uri", '[source]\nuri = "http://example.com/cam.mjpg"\n'),
        ("http fallback uri", '[source]\nfallback_uris = ["file:/x.avi", "http://example.com/"]\n'),
        ("duplicate key", "[monitor]\nhz = 10.0\nhz = 20.0\n"),
        ("duplicate table", "[monitor]\n[monitor]\n"),
        ("unterminated string", '[source]\nuri = "file:/x\n'),
        ("not a table", "monitor = 5\n"),
        ("list of tables", "[[monitor]]\nhz = 10.0\n"),
    ]
    out = [(name, t.encode(), True) for name, t in cases]
    out += [
        ("invalid UTF-8", text.encode()[:300] + b"\xff\xfe\xc3(\n", True),
        ("random bytes", bytes(rng.randrange(256) for _ in range(4096)), True),
        ("UTF-16", text.encode("utf-16"), True),
        ("BOM", b"\xef\xbb\xbf" + text.encode(), True),
        ("over 1 MiB", text.encode() + b"#" * (1024 * 1024) + b"\n", True),
        ("CRLF line ends", text.replace("\n", "\r\n").encode(), False),
        ("empty", b"", False),
        ("the default file", text.encode(), False),
    ]
    return out


def cases(n: int = 240, seed: int = 14, default_file: Path = DEFAULT_FILE) -> list[tuple[str, bytes, bool]]:
    """``n`` seeded mutations of the default file (1-3 mutations each), then the pathological cases."""
    rng = random.Random(seed)
    base = default_data(default_file)
    out = []
    for i in range(n):
        data, must_fail, what = copy.deepcopy(base), False, []
        for _ in range(rng.choice([1, 1, 2, 3])):
            try:
                data, bad, desc = mutate(data, rng)
            except (IndexError, KeyError):  # the mutation removed what this one targets
                continue
            must_fail |= bad
            what.append(desc)
        out.append((f"mutation {i}: " + "; ".join(what), to_toml(data).encode(), must_fail))
    return out + pathological(default_file)
