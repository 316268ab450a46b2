"""The repository stands alone: its docs cite files that exist and sections that exist.

Every `path/to/file` a document cites (in backticks) must exist; every citation of a
section of docs/METHOD.md (the file's path, then a section sign and the section's name)
must name one of its headings; and nothing may cite material outside the repository.
"""

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
METHOD = ROOT / "docs" / "METHOD.md"
SKIP_DIRS = {".venv", ".git", "node_modules", "__pycache__", ".mypy_cache", ".ruff_cache"}
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".html", ".js", ".css", ".sh", ".xml", ".cfg"}
TEXT_NAMES = {"Makefile", "Dockerfile"}

# Written in pieces so that this file does not match itself.
OUTSIDE = re.compile(
    "|".join(
        (
            "SP" + "EC §",
            r"\.\./" + "shared",
            "FIELD" + "-NOTES",
            "field" + " notes",
            "PA10" + r"\.md",
            "[Ii]ss" + "ue[ -]?[0-9]",
        )
    )
)
BACKTICKED = re.compile(r"`([^`\s]+)`")
PATHLIKE = re.compile(r"^[\w-][\w.-]*(/[\w.-]+)+/?$")
METHOD_CITE = re.compile(r"docs/METHOD\.md §([^,;.()`\"\n]+)")


def _text_files() -> list[Path]:
    out = []
    for p in ROOT.rglob("*"):
        rel = p.relative_to(ROOT)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts):
            continue
        wanted = p.suffix in TEXT_SUFFIXES or p.name in TEXT_NAMES
        if wanted and p.is_file() and ".min." not in p.name:
            out.append(p)
    return out


def _docs() -> list[Path]:
    return [
        *sorted((ROOT / "docs").glob("*.md")),
        ROOT / "README.md",
        ROOT / "models/pa10/README.md",
    ]


def _headings() -> list[str]:
    return [
        m.group(1).strip()
        for m in re.finditer(r"^#{2,4} (.+)$", METHOD.read_text(encoding="utf-8"), re.M)
    ]


def test_nothing_cites_material_outside_the_repository() -> None:
    hits = []
    for p in _text_files():
        for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_the_pattern_would_catch_an_outside_citation() -> None:
    assert OUTSIDE.search("see " + "SP" + "EC §6.4")
    assert OUTSIDE.search("fixed in " + "iss" + "ue 8")
    assert not OUTSIDE.search("see docs/METHOD.md §Joint limits")


@pytest.mark.parametrize("doc", _docs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_cited_repository_path_exists(doc: Path) -> None:
    top = {p.name for p in ROOT.iterdir()}
    missing = []
    for token in BACKTICKED.findall(doc.read_text(encoding="utf-8")):
        if not PATHLIKE.match(token):
            continue
        first = token.split("/", 1)[0]
        if first in top:
            base = ROOT
        elif (doc.parent / first).exists():
            base = doc.parent  # relative to the document (e.g. `assets/marker.png`)
        else:
            continue  # a path inside another, public repository
        if not (base / token).exists():
            missing.append(token)
    assert not missing, f"{doc.relative_to(ROOT)} cites missing files: {missing}"


def test_every_method_section_cited_exists() -> None:
    headings = _headings()
    assert "Units" in headings
    bad = []
    for p in _text_files():
        for cite in METHOD_CITE.findall(p.read_text(encoding="utf-8", errors="replace")):
            name = cite.strip()
            if not any(name == h or name.startswith(h + " ") for h in headings):
                bad.append(f"{p.relative_to(ROOT)}: §{name}")
    assert not bad, "\n".join(bad)


def test_every_server_floor_is_in_the_architecture_table() -> None:
    """Each module the import contract places on a floor is named in docs/ARCHITECTURE.md."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    contracts = {c["id"]: c for c in config["tool"]["importlinter"]["contracts"]}
    layers = contracts["server-floors"]["layers"]
    arch = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
    placed = []
    for layer in layers:
        for tail in re.split(r"[|:]", layer):
            name = tail.strip().strip("()")
            if (ROOT / "server" / name).is_dir() or (ROOT / "server" / f"{name}.py").is_file():
                placed.append(name)
    assert {"sim", "manager", "api", "cli"} <= set(placed)
    missing = [n for n in placed if f"`server/{n}/`" not in arch and f"`server/{n}.py`" not in arch]
    assert not missing, f"docs/ARCHITECTURE.md's floors table lacks {missing}"
