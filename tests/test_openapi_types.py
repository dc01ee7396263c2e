"""static/types/api.d.ts (the dashboard's API types) is what scripts/openapi_types.py makes of
the service's OpenAPI schema now: a changed API model fails here until it is regenerated."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "openapi_types", REPO / "scripts" / "openapi_types.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_api_types_are_the_schemas() -> None:
    script = _script()
    fresh = script.render(script.openapi_schema())
    committed = script.OUT.read_text()
    assert committed == fresh, (
        f"{script.OUT.relative_to(REPO)} is stale: run python scripts/openapi_types.py"
    )


def test_the_types_follow_the_json_schema() -> None:
    ts = _script().ts_type
    assert ts({"anyOf": [{"type": "integer"}, {"type": "null"}]}) == "number | null"
    assert ts({"type": "array", "items": {"enum": ["a", "b"]}}) == '("a" | "b")[]'
    assert ts({"$ref": "#/components/schemas/RunPublic"}) == 'components["schemas"]["RunPublic"]'
    assert ts({"type": "array", "prefixItems": [{"type": "string"}, {"type": "number"}]}) == (
        "[string, number]"
    )
    obj = ts({
        "type": "object",
        "properties": {"a": {"type": "string"}, "b": {"type": "boolean", "default": False},
                       "c-d": {"type": "number"}},
        "required": ["a"],
    })  # fmt: skip
    assert obj == '{\n  a: string;\n  b: boolean;\n  "c-d"?: number;\n}'
    assert ts({"type": "object", "additionalProperties": True}) == (
        "{\n  [key: string]: unknown;\n}"
    )
