"""The package boundaries, read from the source: `pipeline` and `trainer` share only `schemas`.

Each module's imports are read with `ast` (no module is executed), so a boundary crossed inside a
function body or behind `TYPE_CHECKING` is caught too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"pipeline": "superflow.pipeline", "trainer": "superflow.trainer", "schemas": "superflow.schemas"}
# What each package must never import.
FORBIDDEN = {
    "pipeline": ("superflow.trainer",),
    "trainer": ("superflow.pipeline",),
    "schemas": ("superflow.pipeline", "superflow.trainer"),
}


def imported_modules(source: str, *, package: str) -> set[str]:
    """The absolute names of the modules a source file imports (relative imports resolved)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                names.add(f"{base}.{node.module}" if node.module else base)
            elif node.module:
                names.add(node.module)
    return names


def crossings(folder: str) -> list[str]:
    """`file: module` for every forbidden import in one top-level package folder."""
    found = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        relative = path.relative_to(ROOT / folder).with_suffix("")
        package = ".".join((PACKAGES[folder], *relative.parts[:-1]))
        for name in imported_modules(path.read_text(), package=package):
            if name.startswith(FORBIDDEN[folder]):
                found.append(f"{path.relative_to(ROOT)}: {name}")
    return found


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_package_imports_stay_inside_its_boundary(folder: str) -> None:
    assert crossings(folder) == []


def test_imported_modules_sees_every_import_form() -> None:
    source = (
        "import superflow.trainer.losses\n"
        "from superflow.pipeline import graph\n"
        "def f():\n    from ..trainer import cli\n"
        "from . import sibling\n"
    )
    names = imported_modules(source, package="superflow.schemas")
    assert names == {"superflow.trainer.losses", "superflow.pipeline", "superflow.trainer", "superflow.schemas"}
