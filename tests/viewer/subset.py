"""The part of JSON Schema that the viewers' reader accepts, as measured in the real viewer.

Foxglove Studio 1.48's and Lichtblick's ``parseJsonSchema`` turn a topic's
schema into the datatypes that message paths, plots and raw views use; one
field it rejects makes the whole topic fail to load ("Player problem: Error in
topic ..."). ``unreadable()`` states its rules; ``CASES`` are the measurements
behind them: test_viewer's ``test_the_viewer_reads_exactly_the_measured_subset``
opens one channel per case in the real viewer and checks that it fails exactly
where ``unreadable()`` says, and test_messages checks every schema RAMS writes
against ``unreadable()``.
"""

from __future__ import annotations

from typing import Any

SCALARS = ("boolean", "string", "number", "integer")


def unreadable(schema: dict[str, Any], path: str = "") -> list[str]:
    """Where the viewers' reader rejects the object ``schema`` (a message, or a nested object): ``field: why``."""
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return [f"{path or '$'}: an object needs type object and properties"]
    out: list[str] = []
    for name, field in schema["properties"].items():
        at = f"{path}{name}"
        if "oneOf" in field:  # an enum of numbers, as Foxglove's own schemas write theirs
            consts = [a.get("const") for a in field["oneOf"]]
            if not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in consts):
                out.append(f"{at}: oneOf alternatives must be number consts")
            continue
        kind = field.get("type")
        if kind == "object":
            out += unreadable(field, f"{at}.")
        elif kind == "array":
            items = field.get("items")
            item = items.get("type") if isinstance(items, dict) else None
            if item == "object":
                out += unreadable(items, f"{at}[].")
            elif item not in SCALARS or (item == "string" and "contentEncoding" in items):
                out.append(f"{at}: array items need one scalar or object type, got {items!r}")
        elif kind == "string":
            if field.get("contentEncoding", "base64") != "base64":
                out.append(f"{at}: contentEncoding other than base64")
        elif kind not in SCALARS:
            out.append(f"{at}: needs one type of {SCALARS + ('object', 'array')}, got {kind!r}")
    return out


# name: (the schema of a message's one field "f", a value of it (None: the message leaves it out), readable)
CASES: dict[str, tuple[dict[str, Any], Any, bool]] = {
    "boolean": ({"type": "boolean"}, True, True),
    "number_with_bounds_title_description": (
        {"type": "number", "minimum": 0, "maximum": 1, "title": "T", "description": "d"},
        0.5,
        True,
    ),
    "integer_beyond_2_53_bounds": ({"type": "integer", "minimum": -(2**63) + 1, "maximum": 2**63 - 1}, 5, True),
    "const_with_type": ({"type": "integer", "const": 3}, 3, True),
    "const_without_type": ({"const": 3}, 3, False),
    "enum_with_type": ({"type": "string", "enum": ["NANO", "SMALL"]}, "NANO", True),
    "enum_without_type": ({"enum": ["NANO", "SMALL"]}, "NANO", False),
    "type_list_with_null": ({"type": ["number", "null"]}, None, False),
    "type_null": ({"type": "null"}, None, False),
    "anyOf_with_null": ({"anyOf": [{"type": "number"}, {"type": "null"}]}, None, False),
    "anyOf_beside_a_type": ({"type": "number", "anyOf": [{"minimum": 0}]}, 1, True),
    "allOf": ({"allOf": [{"type": "number"}]}, 1, False),
    "ref": ({"$ref": "#/$defs/X"}, 1, False),
    "oneOf_number_consts": ({"oneOf": [{"title": "A", "const": 0}, {"title": "B", "const": 1}]}, 1, True),
    "oneOf_string_consts": ({"oneOf": [{"title": "A", "const": "a"}]}, "a", False),
    "oneOf_with_null": ({"oneOf": [{"type": "number"}, {"type": "null"}]}, None, False),
    "string_base64": ({"type": "string", "contentEncoding": "base64"}, "AAEC", True),
    "object_with_properties": ({"type": "object", "properties": {"sec": {"type": "integer"}}}, {"sec": 1}, True),
    "object_free_form_empty_properties": ({"type": "object", "properties": {}}, {"any": 1}, True),
    "object_without_properties": ({"type": "object"}, {"any": 1}, False),
    "array_of_numbers_bounded": (
        {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
        [1] * 4,
        True,
    ),
    "array_of_objects": (
        {"type": "array", "items": {"type": "object", "properties": {"x": {"type": "number"}}}},
        [{"x": 1}],
        True,
    ),
    "array_without_items": ({"type": "array"}, [1], False),
    "array_of_arrays": ({"type": "array", "items": {"type": "array", "items": {"type": "number"}}}, [[1]], False),
    "array_of_untyped_enum": ({"type": "array", "items": {"enum": ["a"]}}, ["a"], False),
    "field_left_out_of_the_message": ({"type": "number"}, None, True),  # the message is {}
}
