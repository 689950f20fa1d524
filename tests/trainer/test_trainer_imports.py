"""The trainer's import graph, read from the source with `ast` (nothing is executed).

No two files import each other through any chain, no two folders either (a folder loop is how file
loops start: `downstream` and `robustness` had one), and a name is imported from the module that
defines it, never through a package `__init__` that only passes it on.
"""

from __future__ import annotations

import ast
from pathlib import Path

TRAINER = Path(__file__).resolve().parents[2] / "trainer"
PREFIX = "superflow.trainer"


def _module(path: Path) -> str:
    parts = path.relative_to(TRAINER).with_suffix("").parts
    return ".".join((PREFIX, *(parts[:-1] if parts[-1] == "__init__" else parts)))


MODULES = {_module(p): p for p in sorted(TRAINER.rglob("*.py"))}


def _imports(path: Path) -> list[tuple[str, str | None]]:
    """(module, name) for every `from module import name` (name None for `import module`), absolute."""
    package = _module(path) if path.name == "__init__.py" else _module(path).rpartition(".")[0]
    found: list[tuple[str, str | None]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            found += [(base, alias.name) for alias in node.names]
    return [(module, name) for module, name in found if module.startswith(PREFIX)]


def _target(module: str, name: str | None) -> str:
    """The trainer file an import loads: the submodule when `name` is one, else the module itself."""
    return f"{module}.{name}" if name and f"{module}.{name}" in MODULES else module


def file_graph() -> dict[str, set[str]]:
    return {m: {_target(*imp) for imp in _imports(p)} - {m} for m, p in MODULES.items()}


def loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def _folder(module: str) -> str:
    return module.removeprefix(PREFIX + ".").split(".")[0]


def test_loops_finds_a_loop_and_only_the_loop() -> None:
    assert loops({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert loops({"a": {"b"}, "b": set()}) == []


def test_no_file_of_the_trainer_imports_itself_through_others() -> None:
    assert loops(file_graph()) == []


def test_no_folder_of_the_trainer_imports_itself_through_others() -> None:
    folders: dict[str, set[str]] = {}
    for module, targets in file_graph().items():
        folders.setdefault(_folder(module), set()).update(_folder(t) for t in targets if _folder(t) != _folder(module))
    assert loops(folders) == []


def _defined(init: Path) -> set[str]:
    """Names a package `__init__` defines itself (functions, classes, assignments)."""
    names: set[str] = set()
    for node in ast.parse(init.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(t.id for t in targets if isinstance(t, ast.Name))
    return names


def test_names_are_imported_from_the_module_that_defines_them() -> None:
    found = []
    for module, path in MODULES.items():
        for source, name in _imports(path):
            init = MODULES.get(source)
            if name is None or init is None or init.name != "__init__.py" or f"{source}.{name}" in MODULES:
                continue
            if name not in _defined(init):
                found.append(f"{path.relative_to(TRAINER.parent)}: {name} from {source}")
    assert found == []
