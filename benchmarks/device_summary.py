"""Summarise a device-check folder (benchmarks/device_check.sh) into summary.md and summary.json.

Reads ``OUT/phases/*.json`` (one status per phase), ``OUT/results/*.json`` (the figures of the
benchmark scripts and the environment) and ``OUT/pytest-cuda.xml`` (JUnit of ``pytest -m cuda``);
writes ``OUT/summary.md`` and ``OUT/summary.json`` and prints the markdown. Standard library only, so
it runs whatever else failed.

Usage: ``python benchmarks/device_summary.py OUT``
"""

from __future__ import annotations

import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

PAPER_GB = {1: 5.7, 2: 5.9, 5: 6.3, 7: 7.0}  # SuperFlow++, GPU memory at batch 1 by sweeps


def _load(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def pytest_results(path: Path) -> dict[str, Any] | None:
    """Counts and the failing tests' ids with the first line of their message."""
    if not path.is_file():
        return None
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        return {"error": f"unreadable JUnit file: {exc}"}
    counts = {"passed": 0, "failed": 0, "skipped": 0}
    failures, skips = [], []
    for case in root.iter("testcase"):
        name = f"{case.get('classname', '')}::{case.get('name', '')}"
        bad = case.find("failure") if case.find("failure") is not None else case.find("error")
        skip = case.find("skipped")
        if bad is not None:
            counts["failed"] += 1
            failures.append(f"{name}: {(bad.get('message') or '').splitlines()[0][:300] if bad.get('message') else ''}")
        elif skip is not None:
            counts["skipped"] += 1
            skips.append(f"{name}: {(skip.get('message') or '')[:200]}")
        else:
            counts["passed"] += 1
    return {**counts, "failures": failures, "skips": skips}


def _fmt(value: Any, spec: str = ".2f") -> str:
    return "—" if value is None else format(value, spec)


def summarise(out: Path) -> tuple[dict[str, Any], str]:
    phases = [p for p in (_load(f) for f in sorted((out / "phases").glob("*.json"))) if p]
    results = {f.stem: _load(f) for f in sorted((out / "results").glob("*.json"))}
    meta = _load(out / "meta.json") or {}
    tests = pytest_results(out / "pytest-cuda.xml")
    summary = {"meta": meta, "phases": phases, "results": results, "pytest_cuda": tests}
    env = results.get("env") or {}
    lines = [f"# Device check {'(CPU DRY RUN: tiny sizes, no GPU figures)' if meta.get('dry_run') else ''}".rstrip(), ""]
    lines.append(f"- machine: {env.get('gpu', 'no GPU')} ({env.get('gpu_memory_gb', '—')} GB), {env.get('cpus')} CPUs; "
                 f"Python {env.get('python')}, torch {env.get('torch')} (CUDA {env.get('torch_cuda')}), "
                 f"onnxruntime {env.get('onnxruntime')} {env.get('ort_providers', '')}, NCCL {env.get('nccl')}")
    lines.append(f"- commit {meta.get('commit', '?')}, started {meta.get('started', '?')}, "
                 f"{meta.get('elapsed_s', '?')} s in all (budget {meta.get('budget_s', '?')} s)")
    lines += ["", "## Phases", "", "| phase | status | seconds | limit |", "|---|---|--:|--:|"]
    lines += [f"| {p['name']} | {p['status']}{(' — ' + p['note']) if p.get('note') else ''} | {p['seconds']} | "
              f"{p['limit']} |" for p in phases]
    lines += ["", "## `pytest -m cuda`", ""]
    if tests is None:
        lines.append("not run (no JUnit file)")
    elif "error" in tests:
        lines.append(tests["error"])
    else:
        lines.append(f"{tests['passed']} passed, {tests['failed']} failed, {tests['skipped']} skipped")
        lines += [f"- FAILED {f}" for f in tests["failures"]]
        if tests["skipped"] and not tests["passed"] and not tests["failed"]:
            lines.append(f"- all skipped: {tests['skips'][0] if tests['skips'] else ''}")
        else:
            lines += [f"- skipped {s}" for s in tests["skips"][:10]]
    lines += ["", "## Pretraining step", "",
              "| run | amp | batch | sweeps | step ms | steps/s | samples/s | data-wait share | peak GPU GB |",
              "|---|---|--:|--:|--:|--:|--:|--:|--:|"]
    for key in ("step_fp32", "step_amp"):
        r = results.get(key)
        if r:
            lines.append(f"| {r['backbone']} x{r['width_scale']} on {r['device']} | {r['amp']} | {r['batch']} | "
                         f"{r['dense_sweeps']} | {r['step_ms']:.0f} | {r['steps_per_s']:.2f} | {r['samples_per_s']:.2f} | "
                         f"{100 * r['data_wait_share']:.1f} % | {_fmt(r.get('cuda_peak_gb'))} |")
        else:
            lines.append(f"| {key} | not run | | | | | | | |")
    for key in ("step_fp32", "step_amp"):
        r = results.get(key)
        if r:
            phases_ms = ", ".join(f"{k} {v:.0f}" for k, v in r["phases_ms"].items())
            lines.append(f"\n{key}: {phases_ms} ms; loader alone {r['loader_samples_per_s']:.1f} samples/s "
                         f"({r['workers']} workers); {r['voxels_per_step']:,.0f} voxels a step")
    lines += ["", "## Peak memory by sweep count (batch 1)", ""]
    mem = results.get("memory")
    if mem:
        lines += [f"{mem['backbone']} x{mem['width_scale']}, amp {mem['amp']}; measure: {mem['measure']}", "",
                  "| sweeps | dense points | voxels | peak GB | paper GB |", "|--:|--:|--:|--:|--:|"]
        for r in mem["rows"]:
            lines.append(f"| {r['sweeps']} | {r['dense_points']:,.0f} | {r['voxels']:,.0f} | {r['peak_gb']:.2f} | "
                         f"{_fmt(PAPER_GB.get(r['sweeps']), '.1f')} |")
        lines += [f"| {s} | FAILED: {why} | | | |" for s, why in mem.get("failed", {}).items()]
    else:
        lines.append("not run")
    lines += ["", "## Sparse convolution against dense conv3d", ""]
    sp = results.get("sparse_conv")
    if sp:
        lines.append(f"{sp['voxels']:,} voxels, {sp['channels']} channels, {sp['grid_cells']:,} grid cells, on "
                     f"{sp['device']}: map build {sp['map_build_ms']:.2f} ms, sparse conv {sp['sparse_ms']:.2f} ms, "
                     f"dense conv3d {_fmt(sp['dense_ms'])} ms; dense / sparse {_fmt(sp['dense_over_sparse'])}x "
                     f"(with the map build {_fmt(sp['dense_over_sparse_with_build'])}x); max |sparse - dense| "
                     f"{_fmt(sp['max_abs_error_vs_dense'], '.1e')}")
    else:
        lines.append("not run")
    lines.append("")
    return summary, "\n".join(lines)


def main() -> None:
    out = Path(sys.argv[1])
    summary, text = summarise(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
