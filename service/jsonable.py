"""Plain JSON-able values from the service's records: pydantic models, dataclasses, enums, floats."""

from __future__ import annotations

import math
from dataclasses import asdict, is_dataclass

JsonValue = None | bool | int | float | str | list["JsonValue"] | dict[str, "JsonValue"]


def jsonable(value: object) -> JsonValue:
    """Pydantic models -> their JSON dump, dataclasses -> dicts, enums -> their name,
    non-finite floats -> None; containers recursively (dict keys become strings)."""
    if hasattr(value, "model_dump"):
        return value.model_dump(mode="json")
    if is_dataclass(value) and not isinstance(value, type):
        return {k: jsonable(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "name") and hasattr(value, "value") and not isinstance(value, (str, int, float)):
        return value.name
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value  # type: ignore[return-value]
