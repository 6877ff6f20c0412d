"""The JSON Schemas embedded in every recording, generated from messages.py.

RAMS topics get a schema generated from their typed definition (references
inlined, so each schema is one self-contained object, with the layout version
as a ``schema_version`` const); the foxglove topics get Foxglove's official
schemas, vendored unchanged in foxglove/. Nothing here is written by hand:
change messages.py and the schemas, the writer and the readers follow.

The schemas keep to the part of JSON Schema that the viewers' reader (Foxglove
Studio's and Lichtblick's ``parseJsonSchema``) accepts, measured in the real
viewer (tests/viewer/): every field has one ``type`` (``const`` and ``enum``
carry theirs), an object has ``properties`` (``{}`` when free-form), and there
is no ``null``: one field the reader rejects makes the whole topic unreadable.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any, get_args

import msgspec

from ..tiers import SwitchReason, TierName
from .messages import (
    SCHEMA_VERSION,
    TOPICS,
)

__all__ = [
    "FOXGLOVE_DIR",
    "SCHEMAS",
    "generate",
    "schema_data",
]

FOXGLOVE_DIR = Path(__file__).with_name("foxglove")
_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_ENUM_ORDERS = (get_args(TierName), get_args(SwitchReason))


def _json_type(values: list[Any]) -> str:
    """The one JSON type of an ``enum``'s values (the viewers' reader needs a ``type`` beside it)."""
    for name, tp in (("boolean", bool), ("string", str), ("integer", int), ("number", (int, float))):
        if all(isinstance(v, tp) and (tp is bool or not isinstance(v, bool)) for v in values):
            return name
    raise ValueError(f"an enum of mixed types has no one JSON type: {values}")


def _inline(node: Any, defs: dict[str, Any], nulls: bool) -> Any:
    """``node`` with every ``$ref`` replaced by its definition, in the viewers' subset (module docstring).

    ``X | None`` becomes ``X``: the writer leaves a None out (messages.encode). With ``nulls`` (the
    layout versions that wrote ``null``) it stays ``anyOf: [X, null]``, so the schema still
    validates those files when recovery restores it.
    """
    if isinstance(node, list):
        return [_inline(v, defs, nulls) for v in node]
    if not isinstance(node, dict):
        return node
    if "$ref" in node:
        return _inline(defs[node["$ref"].rsplit("/", 1)[-1]], defs, nulls)
    out = {k: _inline(v, defs, nulls) for k, v in node.items()}
    if "enum" in out:  # msgspec sorts a Literal's values; keep the order they are defined in
        out["enum"] = next((list(o) for o in _ENUM_ORDERS if set(o) == set(out["enum"])), out["enum"])
        out = {"type": _json_type(out["enum"]), **out}
    alts = out.get("anyOf")
    if alts and not nulls:
        others = [a for a in alts if a != {"type": "null"}]
        if len(others) != 1:
            raise ValueError(f"a union other than X | None has no place in the viewers' subset: {alts}")
        out.pop("anyOf")
        out.update(others[0])
    if out.get("type") == "object":
        out.setdefault("properties", {})  # a free-form object (``config``, ``detail``)
    return out


def generate(topic: str, version: int = SCHEMA_VERSION) -> dict[str, Any]:
    """The JSON Schema of ``topic`` at layout ``version``."""
    spec = TOPICS[topic]
    if spec.foxglove:
        official: dict[str, Any] = json.loads((FOXGLOVE_DIR / f"{spec.schema_name.split('.', 1)[1]}.json").read_text())
        return official
    raw = msgspec.json.schema(spec.versions[version])
    schema = _inline(raw, raw.get("$defs", {}), nulls=version < 3)
    order = ["schema_version", *spec.versions[version].__annotations__]  # the definition's order
    props = {k: schema["properties"][k] for k in order if k in schema["properties"]}
    props["schema_version"] = {"type": "integer", "const": version}
    required = ["schema_version"] + [k for k in schema.get("required", []) if k != "schema_version"]
    return {
        "$schema": _DRAFT,
        "title": spec.schema_name,
        **{k: v for k, v in schema.items() if k != "title"},
        "properties": props,
        "required": required,
    }


@cache
def schema_data(topic: str, version: int = SCHEMA_VERSION) -> tuple[str, bytes]:
    """(schema name, jsonschema bytes) of a RAMS topic, exactly as the writer records them."""
    return TOPICS[topic].schema_name, json.dumps(generate(topic, version)).encode()


# topic -> (schema name, schema) of the current version, as embedded in every new file
SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {t: (TOPICS[t].schema_name, generate(t)) for t in TOPICS}
