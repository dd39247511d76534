"""The config's values in the types its JSON schema asks for, before validation.

Snakemake hands the values nested in a ``--config`` mapping over as strings
(``--config undistort='{processing_width: 480}'`` gives ``{"processing_width": "480"}``), which
the schema then rejects ("'480' is not of type 'integer', 'null'"). :func:`coerce_config_types`
parses such strings with YAML's rules where the schema's type does not admit a string.
"""

from __future__ import annotations

from typing import Any

import yaml

__all__ = ["coerce_config_types"]

_PYTHON_TYPES = {
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def _coerce_string(value: str, types: list[str]) -> Any:
    """``value`` parsed as YAML if the result has one of ``types`` (``1e-4``, a float that
    YAML 1.1 reads as a string, parsed as a float where a number is asked for), else
    ``value`` unchanged (validation then names it)."""
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        return value
    if isinstance(parsed, str) and "number" in types:
        try:
            parsed = float(parsed)
        except ValueError:
            return value
    if any(_PYTHON_TYPES[t](parsed) for t in types if t in _PYTHON_TYPES):
        return parsed
    return value


def coerce_config_types(value: Any, schema: dict) -> Any:
    """``value`` with every string that ``schema`` wants as an integer, number, boolean or
    null parsed with YAML's rules (``"480"`` -> 480, ``"-1"`` -> -1, ``"null"`` -> None,
    ``"true"`` -> True), where the schema's ``type`` does not admit a string; recursively
    through ``properties``, ``additionalProperties`` and ``items``. A new value; ``value``
    is not changed. Strings that do not parse to an admitted type stay strings.

    >>> schema = {"properties": {"undistort": {"properties": {
    ...     "processing_width": {"type": ["integer", "null"]}}}}}
    >>> coerce_config_types({"undistort": {"processing_width": "480"}}, schema)
    {'undistort': {'processing_width': 480}}
    """
    if isinstance(value, dict):
        properties = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        coerced = {}
        for key, item in value.items():
            item_schema = properties.get(key, extra if isinstance(extra, dict) else {})
            coerced[key] = coerce_config_types(item, item_schema)
        return coerced
    if isinstance(value, list):
        items = schema.get("items")
        return [coerce_config_types(v, items) for v in value] if isinstance(items, dict) else value
    if isinstance(value, str):
        types = schema.get("type", [])
        types = [types] if isinstance(types, str) else types
        if types and "string" not in types:
            return _coerce_string(value, types)
    return value
