"""The shell and Python blocks of README.md and docs/*.md: each one is either run here on tiny data
(the synthetic world, the synthetic SemanticKITTI writer) with its placeholders filled in, or listed in
SKIPPED with the reason it cannot run in the suite. A new block in neither table fails the inventory
test, so no block is left out unnoticed.

A RUN entry runs the block's first `lines` lines (all when None) after `subs` (text -> text, with
{tmp}, {world}, {version}, {kitti} and {shards} filled in); the lines it leaves out say why in `rest`.
`make` lines run as `make -n` (the targets and their variables, not the 15-minute installs and demos).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = (REPO / "README.md", *sorted((REPO / "docs").glob("*.md")))
FENCE = re.compile(r"^```(bash|python)\n(.*?)^```", re.S | re.M)
BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class Run:
    subs: dict[str, str] = field(default_factory=dict)
    lines: int | None = None
    rest: str = ""
    stdin: str = ""


KITTI = {"/data/semantic_kitti": "{kitti}", "--out K ": "--out {tmp}/K ", "--out K\n": "--out {tmp}/K\n"}
RUN: dict[tuple[str, str], Run] = {
    ("README.md", "make demo"): Run(),
    ("README.md", ".venv/bin/superflow-pipeline inspect data/demo/shards"): Run(
        {"data/demo/shards": "{shards}", "/tmp/png": "{tmp}/png", ".venv/bin/": ""}, lines=2,
        rest="evaluate and the ablation's pretrain need the demo's trained runs (make demo, 15+ min)"),
    ("README.md", "make preprocess DATASET=nuscenes"): Run(lines=3, rest="the other lines are templates (DIR, OUT, ...)"),
    ("README.md", "superflow-pipeline run --dataset semantickitti"): Run(
        {**KITTI, "[dataset.split=valid]": "dataset.split=valid", "/data/nuscenes": "{world}",
         "--dataset nuscenes --dataroot {world}": "--dataset nuscenes --dataroot {world} --version {version}",
         "--out N": "--out {tmp}/N", "--out {tmp}/K   #": "--out {tmp}/K2   #"}),
    ("README.md", "from dask.distributed import LocalCluster"): Run(
        {"n_workers=4": "n_workers=1", "scheduler_port=8786": "scheduler_port=0"}, stdin="\n"),
    ("README.md", "import dask.array as da"): Run({"OUT/": "{shards}/"}),
    ("docs/FEATURES.md", "import resource, time"): Run(),
    ("docs/ROBUSTNESS.md", "superflow-pipeline scans --dataset semantickitti"): Run(
        KITTI, lines=1, rest="finetune and evaluate --corruptions all train for minutes (tests/trainer cover them)"),
    ("docs/ROBUSTNESS.md", "make preprocess DATASET=nuscenes"): Run(
        lines=1, rest="the trainer lines need the nuScenes shards and trained runs"),
}

SKIPPED: dict[tuple[str, str], str] = {
    ("README.md", "dask scheduler --port 8786"): "starts long-lived servers; checked by hand with python -m dask "
                                                  "scheduler/worker and --scheduler tcp:// on synthetic SemanticKITTI",
    ("README.md", "superflow-pipeline export-vfm --arch segformer"): "needs pretrained weights (a folder or hub id); "
                                                                     "tests/pipeline/vfm export --random-init --tiny",
    ("README.md", "superflow-pipeline run --dataroot /data/nuscenes"): "the real nuScenes and a real teacher checkpoint",
    ("README.md", "superflow-train pretrain --data OUT"): "a template (OUT, RUN, FILE); tests/trainer/pretrain run it",
    ("README.md", "superflow-train linear-probe --data D"): "templates over trained runs; tests/trainer/downstream",
    ("README.md", "superflow-train semi --data D"): "templates over trained runs; tests/trainer/semi",
    ("docs/ADDING_A_DATASET.md", "# pipeline/datasets/catalog.py"): "run by tests/pipeline/datasets/"
                                                                    "test_adding_a_dataset_doc.py",
    ("docs/ADDING_A_DATASET.md", '"""The toy adapter'): "run by tests/pipeline/datasets/test_adding_a_dataset_doc.py",
    ("docs/ADDING_A_DATASET.md", "from tests.pipeline.datasets.adapter_contract"): "a pytest test body; "
                                                                                   "test_adding_a_dataset_doc.py runs it",
    ("docs/ADDING_A_DATASET.md", "from superflow.pipeline.dag import RunOptions"): "a test body over a pytest "
                                                                                   "tmp_path; test_adding_a_dataset_doc.py",
    ("docs/DATASETS.md", "superflow-pipeline run --dataset semanticposs"): "templates over a real dataset and "
                                                                           "pretrained runs; docs/DATASETS.md's test",
    ("docs/FEATURE_CLUSTERS.md", "superflow-pipeline run --dataroot /data/nuscenes"): "the real nuScenes",
    ("docs/GPU.md", "pip install --no-deps -e ."): "a CUDA machine's own torch",
    ("docs/GPU.md", "bash benchmarks/device_wheels.sh"): "downloads wheels / needs a GPU; the dry run is "
                                                         "tests/benchmarks/test_device_check.py",
    ("docs/ROBUSTNESS.md", "superflow-train evaluate --data D"): "a template over trained runs; tests/trainer/robustness",
    ("docs/SHARDS.md", "from pathlib import Path"): "run by tests/schemas/test_schemas_document.py",
    ("docs/SHARDS.md", "from superflow.schemas import FRAMES"): "a fragment over OUT; the block before it is run",
    ("docs/VIEW_CONSISTENCY.md", ".venv/bin/python benchmarks/view_consistency_stats.py"): "~10 min at its sizes; "
                                 "tests/benchmarks/test_every_script_runs.py runs it at its smallest",
    ("README.md", "superflow-train ablate --grid components --seeds 3 --data SHARDS"): "templates (SHARDS, DIR); "
                                 "tests/trainer/ablate run the command on tiny shards",
    ("README.md", "superflow-pipeline demo --workdir /tmp/ablate-demo"): "the measured ablation: hours of CPU "
                                 "(the README says how it was run); tests/trainer/ablate run it on tiny shards",
    ("docs/ABLATE.md", "superflow-train ablate --grid components|sweeps"): "a synopsis (SHARDS, DIR, choices); "
                                 "tests/trainer/ablate",
    ("docs/ABLATE.md", "cp -r /tmp/ablate-demo/shards /tmp/ablate-novc"): "needs the demo's shards (make demo, "
                                 "15+ min); tests/trainer/ablate cover --row-data",
}


def doc_blocks() -> dict[tuple[str, str], tuple[str, str]]:
    """(doc file, the block's first line up to its first comment) -> (language, text)."""
    out = {}
    for doc in DOCS:
        for match in FENCE.finditer(doc.read_text(encoding="utf-8")):
            out[(str(doc.relative_to(REPO)), match.group(2).lstrip())] = (match.group(1), match.group(2))
    return out


def _find(key: tuple[str, str]) -> tuple[str, str]:
    hits = [v for (doc, text), v in doc_blocks().items() if doc == key[0] and text.startswith(key[1])]
    assert len(hits) == 1, f"{key}: {len(hits)} blocks match"
    return hits[0]


def test_every_block_is_run_or_skipped_with_a_reason() -> None:
    listed = [*RUN, *SKIPPED]
    for doc, text in doc_blocks():
        owners = [k for k in listed if k[0] == doc and text.startswith(k[1])]
        assert len(owners) == 1, f"{doc}: the block starting {text[:60]!r} is in {len(owners)} entries of RUN/SKIPPED"
    for key in listed:
        _find(key)


@pytest.fixture(scope="module")
def fill(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> dict[str, str]:  # type: ignore[no-untyped-def]
    from superflow.synth.kitti import write_synthetic_kitti
    from tests.pipeline.run_helpers import baseline_output

    kitti = write_synthetic_kitti(tmp_path_factory.mktemp("docs_kitti"), sequences=("00", "08"),
                                  scans_per_sequence=2, azimuth_steps=64, beams=32)
    return {"world": str(tiny_world.dataroot), "version": tiny_world.version, "kitti": str(kitti.root),
            "shards": str(baseline_output(tmp_path_factory, tiny_world))}


def _script(key: tuple[str, str], entry: Run, values: dict[str, str]) -> tuple[str, str]:
    language, text = _find(key)
    lines = text.splitlines()
    if entry.lines is not None:
        lines = lines[:entry.lines]
    text = "\n".join(lines) + "\n"
    for old, new in entry.subs.items():
        text = text.replace(old, new)
    for name, value in values.items():
        text = text.replace("{" + name + "}", value)
    if language == "bash":
        text = re.sub(r"^make ", f"make -n -C {REPO} ", text, flags=re.M)
    return language, text


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(RUN), ids=lambda k: f"{k[0]}:{k[1][:40]}")
def test_block_runs_on_tiny_data(key: tuple[str, str], fill: dict[str, str], tmp_path: Path) -> None:
    entry = RUN[key]
    language, text = _script(key, entry, {**fill, "tmp": str(tmp_path)})
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    command = ["bash", "-euo", "pipefail", "-c", text] if language == "bash" else [sys.executable, "-c", text]
    done = subprocess.run(command, cwd=tmp_path, env=env, input=entry.stdin, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, f"{key}\n{text}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
