"""benchmarks/device_check.sh --cpu-dry-run: every phase runs on the CPU and the summary says so."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "device_check.sh"
PHASES = ["venv", "wheels", "project", "env", "pytest-cuda", "data", "step-fp32", "step-amp", "sparse-conv", "memory"]


@pytest.mark.slow  # ~40 s of CPU (nine short processes), more wall time on a loaded machine
def test_cpu_dry_run_runs_every_phase_and_summarises_them(tmp_path: Path) -> None:
    out = tmp_path / "check"
    env = {k: v for k, v in os.environ.items() if k != "SUPERFLOW_CUDA_TESTS_ON"}
    env.update(OMP_NUM_THREADS="1")
    env.pop("PYTHON", None)
    default_python = REPO / ".venv" / "bin" / "python"
    if not default_python.is_file():  # no clone venv (the script would take python3): name this interpreter
        env["PYTHON"] = sys.executable
    done = subprocess.run(["bash", str(SCRIPT), "--cpu-dry-run", str(out)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=900)
    log = (out / "device_check.log").read_text() if (out / "device_check.log").is_file() else ""
    assert done.returncode == 0, done.stderr[-2000:] + log[-4000:]
    assert done.stdout.startswith("# Device check (CPU DRY RUN")

    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["dry_run"] is True and summary["meta"]["device"] == "cpu"
    assert summary["meta"]["python"] == env.get("PYTHON", str(default_python))  # the docs' command, as written
    phases = {p["name"]: p["status"] for p in summary["phases"]}
    assert list(phases) == PHASES
    # Without a wheel folder (a clean clone) the wheels phase is skipped; everything else must run.
    assert all(status == "ok" for name, status in phases.items() if name != "wheels"), phases
    assert phases["wheels"] in ("ok", "skipped")

    env_info = summary["results"]["env"]
    assert env_info["torch_ok"] is True and env_info["cuda_available"] is False
    assert Path(env_info["executable"]).parent.parent == out / "work" / "venv"  # the check's own venv
    tests = summary["pytest_cuda"]
    assert tests["failed"] == 0 and tests["passed"] == 0 and tests["skipped"] >= 10  # no GPU: all skipped

    fp32, amp = summary["results"]["step_fp32"], summary["results"]["step_amp"]
    assert (fp32["amp"], amp["amp_requested"], amp["amp"]) == ("off", "auto", "off")  # AMP is CUDA-only
    for step in (fp32, amp):
        assert step["device"] == "cpu" and step["batch"] == 2 and step["dense_sweeps"] == 2
        assert step["steps_per_s"] > 0 and 0.0 <= step["data_wait_share"] <= 1.0 and "cuda_peak_gb" not in step
    memory = summary["results"]["memory"]
    assert [r["sweeps"] for r in memory["rows"]] == [1] and memory["rows"][0]["paper_gb"] == 5.7
    assert memory["failed"] == {}
    sparse = summary["results"]["sparse_conv"]
    assert sparse["device"] == "cpu" and sparse["max_abs_error_vs_dense"] < 1e-4

    text = (out / "summary.md").read_text()
    for needle in ("| pytest-cuda | ok |", "| 1 | ", "5.7", "dense / sparse", "skipped"):
        assert needle in text, needle
    assert "=== phase memory: ok" in log and not (out / "work" / "shards").exists()  # the shards are removed
