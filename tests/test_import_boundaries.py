"""The package boundaries, read from the source: `pipeline` and `trainer` share only `schemas`.

Each module's imports are read with `ast` (no module is executed), so a boundary crossed inside a
function body or behind `TYPE_CHECKING` is caught too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"pipeline": "superflow.pipeline", "trainer": "superflow.trainer", "schemas": "superflow.schemas",
            "synth": "superflow.synth"}
# What each package must never import.
FORBIDDEN = {
    "pipeline": ("superflow.trainer",),
    "trainer": ("superflow.pipeline",),
    "schemas": ("superflow.pipeline", "superflow.trainer"),
    "synth": ("superflow.trainer",),  # the synthetic world writes datasets in the formats pipeline/ reads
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


# ----- inside the pipeline: stage cores are pure, the synthetic world stays out of production -----
STAGE_CORE_FORBIDDEN = (
    "superflow.pipeline.datasets", "superflow.pipeline.run", "superflow.pipeline.tools", "superflow.synth",
    "superflow.schemas.groups", "superflow.schemas.tables", "superflow.schemas.atomic",
    "zarr", "pyarrow", "cv2", "os", "shutil", "pathlib", "io", "tempfile", "zipfile", "pickle",
)
# Where pipeline/ may import the synthetic world (superflow.synth): the commands that generate it.
SYNTH_USERS = ("pipeline/demo.py", "pipeline/cli.py", "pipeline/commands.py", "pipeline/commands_scans.py")


def _imports(path: Path) -> set[str]:
    relative = path.relative_to(ROOT / "pipeline").with_suffix("")
    return imported_modules(path.read_text(), package=".".join(("superflow.pipeline", *relative.parts[:-1])))


def _calls_open(path: Path) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "open"
               for n in ast.walk(ast.parse(path.read_text())))


def test_stage_cores_read_no_dataset_and_no_file() -> None:
    found = []
    for path in sorted((ROOT / "pipeline" / "stages").glob("*.py")):
        bad = sorted(n for n in _imports(path) if n == "os" or n.startswith(tuple(f for f in STAGE_CORE_FORBIDDEN if f != "os")))
        bad += ["open()"] if _calls_open(path) else []
        found += [f"{path.relative_to(ROOT)}: {name}" for name in bad]
    assert found == []


def test_no_production_module_imports_the_synthetic_world() -> None:
    found = []
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        if rel.startswith(SYNTH_USERS):
            continue
        found += [f"{rel}: {n}" for n in _imports(path) if n.startswith("superflow.synth")]
    assert found == []


def test_settings_import_no_implementation() -> None:
    """The config layer is dataclasses only: reading a config loads no backend, network or dataset."""
    allowed = ("superflow.pipeline.superpixels.settings", "superflow.pipeline.teachers.settings",
               "superflow.pipeline.base.errors", "superflow.schemas")
    names = {n for n in _imports(ROOT / "pipeline" / "run" / "settings.py") if n.startswith("superflow.")}
    assert sorted(n for n in names if not n.startswith(allowed)) == []
    code = ("import sys, superflow.pipeline.run.settings as s; s.PipelineConfig(); "
            "print(sorted(m for m in ('torch', 'cv2', 'skimage', 'onnxruntime') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
