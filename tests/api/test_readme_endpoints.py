"""README.md's endpoint tables name every route of the app, and only routes it has.

A documented path segment that lists its values (``figures/{joints|error|…}.png``) lists
exactly the values the route takes.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from server.app import create_app
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
METHODS = ("GET", "POST", "PATCH", "DELETE")


def readme_endpoints() -> dict[tuple[str, str], list[list[str] | None]]:
    """(method, path with every {…} as {}) → per {…} segment its listed values (None: a name).

    Reads the first cell of each table row: `` `POST /api/runs/{id}/stop` · `/pause` `` is
    three endpoints (a code span starting with / replaces the last segment of the one before).
    """
    found: dict[tuple[str, str], list[list[str] | None]] = {}
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for line in text.splitlines():
        if not line.startswith("| `"):
            continue
        first_cell = re.split(r"(?<!\\)\|", line)[1]
        method, path = None, ""
        for span in re.findall(r"`([^`]+)`", first_cell):
            words = span.split()
            if words[0] in METHODS:
                method, path = words[0], words[1]
            elif span.startswith("/") and method is not None:
                path = path.rsplit("/", 1)[0] + span
            else:
                continue
            bare = path.split("?")[0].replace("\\|", "|")
            params: list[list[str] | None] = []
            for inner in re.findall(r"\{([^}]*)\}", bare):
                params.append(inner.split("|") if "|" in inner else None)
            found[(method, re.sub(r"\{[^}]*\}", "{}", bare))] = params
    return found


@pytest.fixture(scope="module")
def schema(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data"), web_dir=ROOT / "web"))
    return app.openapi()


def app_endpoints(schema: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """(method, path with every {…} as {}) → the operation."""
    out = {}
    for path, ops in schema["paths"].items():
        for method, op in ops.items():
            out[(method.upper(), re.sub(r"\{[^}]*\}", "{}", path))] = op | {"path": path}
    return out


def path_values(schema: dict[str, Any], op: dict[str, Any], name: str) -> list[str] | None:
    """The values a path parameter takes (its enum), None when it takes any string."""
    for param in op.get("parameters", []):
        if param["in"] == "path" and param["name"] == name:
            sub = param["schema"]
            if "$ref" in sub:
                sub = schema["components"]["schemas"][sub["$ref"].rsplit("/", 1)[1]]
            return list(sub["enum"]) if "enum" in sub else None
    raise AssertionError(f"{op['path']} has no path parameter {name}")


def test_the_parser_reads_the_tables() -> None:
    documented = readme_endpoints()
    assert ("POST", "/api/runs/{}/pause") in documented  # from `/pause` after `…/stop`
    assert ("GET", "/api/presets/{}") in documented  # the second span of a cell
    assert len(documented) >= 25


def test_every_route_is_in_the_readme_and_every_documented_one_exists(
    schema: dict[str, Any],
) -> None:
    documented, served = readme_endpoints(), app_endpoints(schema)
    assert sorted(set(served) - set(documented)) == [], "routes the README does not name"
    assert sorted(set(documented) - set(served)) == [], "README endpoints the app lacks"


def test_a_listed_path_segment_names_exactly_the_values_the_route_takes(
    schema: dict[str, Any],
) -> None:
    served = app_endpoints(schema)
    for key, listed in readme_endpoints().items():
        op = served[key]
        names = re.findall(r"\{([^}]*)\}", op["path"])
        for name, values in zip(names, listed, strict=True):
            if values is not None:
                assert sorted(values) == sorted(path_values(schema, op, name) or []), (key, name)
