"""The house's import rules, read from the source (docs/ARCHITECTURE.md draws them).

Each module's imports are read with `ast` (no module is executed), so an import inside a function
body or behind `TYPE_CHECKING` counts too. Three rules, with no exception list:

1. **No loop of files, nor of folders**: the graph of module imports across `schemas/`, `pipeline/`,
   `trainer/`, `synth/` and `superflow/` has no cycle (`from package import name` counts as importing
   the module `package.name` when that is a module, else the package's `__init__`), and neither has the
   graph of their first-level folders (a module directly in a package counts as a folder of its own).
2. **Packages import downwards only**: `schemas` (the contract) imports none of ours; `pipeline` and
   `trainer` import `schemas` only, never each other; `synth` (the synthetic world, a dataset writer
   with an adapter for the pipeline) imports `pipeline` and `schemas`; `superflow/` (the entry points
   and the doc generators) may import them all.
3. **Inside the pipeline, floors**: every module lives in a folder (no loose modules), and a folder
   imports only folders on lower floors (`PIPELINE_FLOORS`).

Plus two guards of the pipeline's own: stage cores read no dataset and no file; the config layer
imports no implementation.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"schemas": "superflow.schemas", "pipeline": "superflow.pipeline", "trainer": "superflow.trainer",
            "synth": "superflow.synth", "superflow": "superflow"}
# What each package may import of ours (besides itself).
MAY_IMPORT = {
    "schemas": (),
    "pipeline": ("schemas",),
    "trainer": ("schemas",),
    "synth": ("pipeline", "schemas"),
    "superflow": ("pipeline", "trainer", "synth", "schemas"),
}
# pipeline/'s folders, lowest floor first: a folder imports only folders on lower floors.
PIPELINE_FLOORS = (
    ("base",),                           # errors, records, geometry, projection
    ("dag", "datasets", "teachers"),     # the engine, the adapters, the 2D teachers
    ("superpixels",),                    # the superpixel backends (over the teachers)
    ("stages", "vfm"),                   # the stage cores; exporting VFMs to the superpixel contract
    ("run",),                            # the method wired on the engine: graph, inputs, outputs, run_preprocess
    ("tools",),                          # validate, inspect, provenance, visualize
    ("cli",),                            # the pipeline's commands
)


def module_index() -> dict[str, tuple[Path, str]]:
    """Every module of the five packages: dotted name -> (file, the package its relative imports start from)."""
    index: dict[str, tuple[Path, str]] = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            name = ".".join((package, *parts))
            if parts[-1] == "__init__":
                name = name.removesuffix(".__init__")
                index[name] = (path, name)
            else:
                index[name] = (path, name.rsplit(".", 1)[0])
    return index


def imported_names(source: str, *, package: str) -> Iterator[tuple[str, tuple[str, ...]]]:
    """(module, names imported from it) for every import of a source file, relative ones resolved."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            module = node.module
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                module = f"{base}.{node.module}" if node.module else base
            if module:
                yield module, tuple(alias.name for alias in node.names)


def imported_modules(source: str, *, package: str) -> set[str]:
    """The absolute names of the modules a source file imports."""
    return {module for module, _ in imported_names(source, package=package)}


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of ours it imports (a submodule where `from package import submodule`)."""
    index = module_index()
    graph: dict[str, set[str]] = {}
    for name, (path, package) in index.items():
        targets = set()
        for module, names in imported_names(path.read_text(), package=package):
            found = [f"{module}.{n}" for n in names if f"{module}.{n}" in index]
            if len(found) < len(names) or not names:
                found.append(module)
            for target in found:
                while target not in index and "." in target:
                    target = target.rsplit(".", 1)[0]
                if target in index and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    order: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        order[node] = low[node] = len(order)
        stack.append(node)
        for nxt in sorted(graph[node]):
            if nxt not in order:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], order[nxt])
        if low[node] == order[node]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for node in sorted(graph):
        if node not in order:
            visit(node)
    return found


def package_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in PACKAGES and parts[1] != "superflow" else "superflow"


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_loop_of_files(package: str) -> None:
    """Per package, so that a loop inside one package names it (trainer/ is being untangled separately)."""
    assert [c for c in cycles(import_graph()) if package_of(c[0]) == package] == []


def folder_of(module: str) -> str:
    """`superflow.<package>.<folder>` of a module (the module itself when it lies directly in a package)."""
    parts = module.split(".")
    return ".".join(parts[:3]) if package_of(module) != "superflow" else ".".join(parts[:2])


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_no_loop_of_folders(package: str) -> None:
    folders: dict[str, set[str]] = {}
    for module, targets in import_graph().items():
        folders.setdefault(folder_of(module), set()).update(folder_of(t) for t in targets)
    for source, targets in list(folders.items()):
        targets.discard(source)
        for target in targets:
            folders.setdefault(target, set())
    assert [c for c in cycles(folders) if package_of(c[0]) == package] == []


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_packages_import_downwards_only(package: str) -> None:
    graph = import_graph()
    allowed = {package, *MAY_IMPORT[package]}
    found = sorted(f"{m} -> {t}" for m, targets in graph.items() if package_of(m) == package
                   for t in targets if package_of(t) not in allowed)
    assert found == []


def test_pipeline_folders_import_lower_floors_only() -> None:
    floor = {folder: level for level, folders in enumerate(PIPELINE_FLOORS) for folder in folders}
    on_disk = {p.name for p in (ROOT / "pipeline").iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert on_disk == set(floor), "every folder of pipeline/ is on one floor of PIPELINE_FLOORS"
    loose = sorted(p.name for p in (ROOT / "pipeline").glob("*.py") if p.name != "__init__.py")
    assert loose == [], "pipeline/ keeps no loose modules: put each in the folder that says what it is"
    found = []
    for module, targets in import_graph().items():
        if not module.startswith("superflow.pipeline."):
            continue
        here = module.split(".")[2]
        for target in targets:
            there = target.split(".")[2] if target.startswith("superflow.pipeline.") else None
            if there is not None and there != here and floor[there] >= floor[here]:
                found.append(f"{module} -> {target}")
    assert sorted(found) == []


def test_the_checks_see_every_import_form_and_find_a_loop() -> None:
    source = (
        "import superflow.trainer.losses\n"
        "from superflow.pipeline import graph\n"
        "def f():\n    from ..trainer import cli\n"
        "from . import sibling\n"
    )
    names = imported_modules(source, package="superflow.schemas")
    assert names == {"superflow.trainer.losses", "superflow.pipeline", "superflow.trainer", "superflow.schemas"}
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


# ----- inside the pipeline: stage cores are pure, the config layer is dataclasses only -----
STAGE_CORE_FORBIDDEN = (
    "superflow.pipeline.datasets", "superflow.pipeline.run", "superflow.pipeline.tools", "superflow.pipeline.cli",
    "superflow.synth", "superflow.schemas.groups", "superflow.schemas.tables", "superflow.schemas.atomic",
    "zarr", "pyarrow", "cv2", "shutil", "pathlib", "io", "tempfile", "zipfile", "pickle",
)


def _imports(path: Path) -> set[str]:
    relative = path.relative_to(ROOT / "pipeline").with_suffix("")
    return imported_modules(path.read_text(), package=".".join(("superflow.pipeline", *relative.parts[:-1])))


def _calls_open(path: Path) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "open"
               for n in ast.walk(ast.parse(path.read_text())))


def test_stage_cores_read_no_dataset_and_no_file() -> None:
    found = []
    for path in sorted((ROOT / "pipeline" / "stages").glob("*.py")):
        bad = sorted(n for n in _imports(path) if n == "os" or n.startswith(STAGE_CORE_FORBIDDEN))
        bad += ["open()"] if _calls_open(path) else []
        found += [f"{path.relative_to(ROOT)}: {name}" for name in bad]
    assert found == []


def test_settings_import_no_implementation() -> None:
    """The config layer is dataclasses only: reading a config loads no backend, network or dataset."""
    allowed = ("superflow.pipeline.superpixels.settings", "superflow.pipeline.teachers.settings",
               "superflow.pipeline.datasets.waymo.options", "superflow.pipeline.base.errors", "superflow.schemas")
    names = {n for n in _imports(ROOT / "pipeline" / "run" / "settings.py") if n.startswith("superflow.")}
    assert sorted(n for n in names if not n.startswith(allowed)) == []
    code = ("import sys, superflow.pipeline.run.settings as s; s.PipelineConfig(); "
            "print(sorted(m for m in ('torch', 'cv2', 'skimage', 'onnxruntime') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
