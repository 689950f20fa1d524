"""`RunDocument`: a run folder's JSON documents, written then read back, and refused when stale."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from superflow.trainer.documents import EVAL, ROBUSTNESS, RunDocument
from superflow.trainer.errors import TrainerError


def test_a_document_reads_back_what_was_written(tmp_path: Path) -> None:
    path = ROBUSTNESS.write(tmp_path / ROBUSTNESS.file, {"seed": 7, "results": [{"miou": 0.5}]})
    assert path == tmp_path / "robustness.json"
    assert ROBUSTNESS.read(tmp_path, make="m", remake="r") == {
        "format": "superflow.robustness", "format_version": 1, "seed": 7, "results": [{"miou": 0.5}]}
    assert [p.name for p in tmp_path.iterdir()] == ["robustness.json"]  # no temporary left


def test_a_missing_document_says_what_to_run(tmp_path: Path) -> None:
    with pytest.raises(TrainerError, match=r"eval.json: no evaluation; run this"):
        EVAL.read(tmp_path, make="run this", remake="unused")


def test_another_format_or_version_is_refused(tmp_path: Path) -> None:
    newer = RunDocument(EVAL.format, EVAL.version + 1, EVAL.file, EVAL.holds)
    newer.write(tmp_path / EVAL.file, {})
    with pytest.raises(TrainerError, match=r"not a superflow.eval v1 file; evaluate again"):
        EVAL.read(tmp_path, make="unused", remake="evaluate again")
    (tmp_path / EVAL.file).write_text(json.dumps({"format": "superflow.robustness", "format_version": 1}))
    with pytest.raises(TrainerError, match="not a superflow.eval v1 file"):
        EVAL.read(tmp_path, make="unused", remake="again")
