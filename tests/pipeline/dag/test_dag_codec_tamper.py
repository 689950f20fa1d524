"""A tampered work-store file is one line naming the command that recomputes it (issue 20.5, 20.6): the
codec rebuilds only the graph's listed types, looked up without importing anything, checks each field's
kind, and refuses every malformed tree as a DataFileError instead of a KeyError, AttributeError,
TypeError, ModuleNotFoundError, RecursionError or a stage crash ("This is a bug")."""

from __future__ import annotations

import io
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from superflow.pipeline.base.errors import DataFileError
from superflow.pipeline.base.records import SceneRecord
from superflow.pipeline.dag import ArtifactStore
from superflow.pipeline.dag.codec import TREE_MEMBER, read_tree, type_name
from superflow.pipeline.stages.neighbours import Neighbours

TYPES = (SceneRecord, Neighbours)
GOOD = {"scene": {"s1": {"__dataclass__": type_name(SceneRecord),
                         "fields": {"name": "scene-1", "sample_tokens": {"__tuple__": ["s1"]}}}},
        "array": {"__ndarray__": 0}}


def write_archive(path: Path, tree: Any, raw_tree: str | None = None) -> Path:
    """An npz laid out as `write_tree` writes one, with any skeleton (valid or not) and one array."""
    members = {TREE_MEMBER: np.frombuffer((raw_tree or json.dumps(tree)).encode(), dtype=np.uint8),
               "0.npy": np.arange(3, dtype=np.float32)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as archive:
        for name, array in members.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, array, allow_pickle=False)
            archive.writestr(name, buffer.getvalue())
    return path


def with_scene(node: Any) -> dict[str, Any]:
    return {**GOOD, "scene": {"s1": node}}


SCENE = GOOD["scene"]["s1"]
TAMPERED = {
    "missing fields": with_scene({"__dataclass__": SCENE["__dataclass__"]}),
    "non-string type path": with_scene({**SCENE, "__dataclass__": 5}),
    "array reference not a number": {**GOOD, "array": {"__ndarray__": "x"}},
    "array reference out of range": {**GOOD, "array": {"__ndarray__": 7}},
    "array reference a bool": {**GOOD, "array": {"__npscalar__": True}},
    "unknown superflow module": with_scene({**SCENE, "__dataclass__": "superflow.nope:X"}),
    "torch lazy module": with_scene({**SCENE, "__dataclass__": "torch:_dynamo.X"}),
    "imported foreign dataclass": with_scene({**SCENE, "__dataclass__": "zarr.core.group:GroupMetadata"}),
    "fields not a mapping": with_scene({**SCENE, "fields": [1, 2]}),
    "field of the wrong kind": with_scene({**SCENE, "fields": {"name": 5, "sample_tokens": {"__tuple__": ["s1"]}}}),
    "tuple item of the wrong kind": with_scene({**SCENE, "fields": {"name": "n", "sample_tokens": {"__tuple__": [3]}}}),
    "tuple tag not a list": with_scene({**SCENE, "fields": {"name": "n", "sample_tokens": {"__tuple__": 5}}}),
    "missing field": with_scene({**SCENE, "fields": {"name": "n"}}),
}


def test_a_well_formed_archive_reads_back(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path, types=TYPES)
    write_archive(store.data_path("st", "u"), GOOD)
    outputs = store.read_outputs("st", "u")
    assert outputs["scene"]["s1"] == SceneRecord("scene-1", ("s1",))
    np.testing.assert_array_equal(outputs["array"], np.arange(3, dtype=np.float32))


@pytest.mark.parametrize("case", sorted(TAMPERED))
def test_a_tampered_tree_is_one_line_naming_the_fix(tmp_path: Path, case: str) -> None:
    store = ArtifactStore(tmp_path, types=TYPES)
    write_archive(store.data_path("st", "u"), TAMPERED[case])
    before = set(sys.modules)
    with pytest.raises(DataFileError) as caught:
        store.read_outputs("st", "u")
    message = str(caught.value)
    assert "\n" not in message and str(store.data_path("st", "u")) in message
    assert "run the same command with --stage st --force" in message, message
    assert set(sys.modules) == before  # no name in the file made the reader import anything


def test_deep_nesting_is_one_line(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path, types=TYPES)
    write_archive(store.data_path("st", "u"), None, raw_tree='{"a": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(DataFileError, match="nests deeper.*--stage st --force"):
        store.read_outputs("st", "u")
    write_archive(store.data_path("st", "u"), None, raw_tree='{"a": ' + "[" * 200 + "]" * 200 + "}")
    with pytest.raises(DataFileError, match="nests deeper than 64 levels"):
        read_tree(store.data_path("st", "u"))


def test_a_type_the_reader_does_not_list_is_refused_even_when_imported(tmp_path: Path) -> None:
    store = ArtifactStore(tmp_path, types=(Neighbours,))
    write_archive(store.data_path("st", "u"), GOOD)
    with pytest.raises(DataFileError, match=r"SceneRecord', which is not one of the 1 stage-output types"):
        store.read_outputs("st", "u")
