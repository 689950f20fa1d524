"""docs/ARCHITECTURE.md's module list is the tree: every folder and module of schemas/, pipeline/,
synth/ and superflow/ (and trainer/'s folders and top-level modules), no more and no fewer."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "ARCHITECTURE.md"
MARKER = "<!-- modules -->"
DETAILED = ("schemas", "pipeline", "synth", "superflow")  # every module listed
SHALLOW = ("trainer",)  # its folders and top-level modules


def documented() -> dict[str, set[str]]:
    """folder ("pipeline/base/") -> the names the doc lists under it."""
    text = DOC.read_text()
    assert text.count(MARKER) == 1, f"{DOC} must hold exactly one {MARKER}"
    match = re.match(r"\s*```text\n(.*?)\n```", text.split(MARKER, 1)[1], re.DOTALL)
    assert match, f"{DOC}: a ```text block must follow {MARKER}"
    listed: dict[str, set[str]] = {}
    folder = ""
    for line in match.group(1).splitlines():
        words = line.split()
        if not line.startswith(" "):
            folder, words = words[0], words[1:]
            assert folder.endswith("/") and folder not in listed, f"{DOC}: {folder!r} listed twice or not a folder"
            listed[folder] = set()
        listed[folder].update(words)
    return listed


def on_disk() -> dict[str, set[str]]:
    tree: dict[str, set[str]] = {}
    for package in DETAILED:
        for init in sorted((ROOT / package).rglob("__init__.py")):
            folder = init.parent
            modules = {p.name for p in folder.glob("*.py") if p.name != "__init__.py"}
            if modules:
                tree[f"{folder.relative_to(ROOT).as_posix()}/"] = modules
    for package in SHALLOW:
        folder = ROOT / package
        tree[f"{package}/"] = ({p.name for p in folder.glob("*.py") if p.name != "__init__.py"}
                               | {f"{p.name}/" for p in folder.iterdir() if (p / "__init__.py").is_file()})
    return tree


def test_the_module_list_is_the_tree() -> None:
    doc, tree = documented(), on_disk()
    assert sorted(set(tree) - set(doc)) == [], "folders missing from docs/ARCHITECTURE.md"
    assert sorted(set(doc) - set(tree)) == [], "folders docs/ARCHITECTURE.md lists that do not exist (or hold no module)"
    differences = {folder: (sorted(tree[folder] - doc[folder]), sorted(doc[folder] - tree[folder]))
                   for folder in tree if tree[folder] != doc[folder]}
    assert differences == {}, "per folder: (on disk, not in the doc), (in the doc, not on disk)"


def test_the_list_covers_every_package_folder() -> None:
    # `pipeline/` itself holds no module (the boundary test requires it), so it is not a folder of the list.
    assert {f.split("/")[0] for f in documented()} == {*DETAILED, *SHALLOW}
