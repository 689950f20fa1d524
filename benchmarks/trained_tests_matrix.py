"""The tests that assert a trained figure, under every CPU kernel x thread setting: value, bound, pass.

A trained figure (a linear-probing margin, a loss that falls) is not bit-reproducible across machines
(README "Reproducibility"), so a test asserting one must hold on any CPU (issue 16). Each such test
module has ``trained_checks(workdir, seed)``, which runs exactly the computation its test asserts on and
returns the figures with their bounds (`tests/trained_checks.py`); this script calls it in a fresh
subprocess per setting (torch reads ``ATEN_CPU_CAPABILITY`` once, at import) and prints one row per
figure. torch's own thread count follows ``OMP_NUM_THREADS``, and the child sets it again explicitly:
the tests' conftests pin one thread, so the 2-thread rows are a perturbation added on purpose.

``--seeds`` adds other seeds. After a few hundred steps a kernel change decorrelates a training run as
much as a seed change does (the guard's pretrained row moves by points, the random-init row, a linear
head on fixed features, by hundredths), so the seed spread says how far a figure may move on machines
not tried here; a bound should hold with room over both. Re-run this after any change to the losses,
the synthetic world or the pipeline's stages that feed the tests' shards.

Usage (from the repository root; exit status 1 when any check fails):
    .venv/bin/python benchmarks/trained_tests_matrix.py [--tests guard,pretrain_loop,...]
        [--capabilities default,avx2,avx512] [--threads 1,2] [--seeds 0] [--workdir DIR] [--json FILE]

Cost: the guard ~3 CPU-minutes a setting at one thread (pipeline, pretraining, two probes), ~6 at
two; the others 5-30 CPU-seconds each, plus ~10 s of imports a subprocess. The full default matrix
(6 settings) is ~30 CPU-minutes; on a loaded machine run pieces (``--tests guard --capabilities avx2``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MARKER = "TRAINED_CHECKS "
# name -> the test module whose `trained_checks` computes what its trained-result tests assert.
TESTS: dict[str, str] = {
    "guard": "tests.trainer.downstream.test_downstream_guard",
    "pretrain_loop": "tests.trainer.pretrain.test_loop",
    "finetune": "tests.trainer.downstream.test_downstream_train",
    "probe_evaluate": "tests.trainer.downstream.test_downstream_evaluate",
    "minkunet_step": "tests.trainer.models.test_minkunet",
    "lovasz_step": "tests.trainer.eval.test_eval_lovasz",
}
CAPABILITIES = ("default", "avx2", "avx512")
THREADS = (1, 2)


def run_child(name: str, workdir: Path, seed: int) -> int:
    """In this process: the checks of test ``name``; prints one marker line of JSON."""
    sys.path.insert(0, str(REPO))
    import torch

    module = importlib.import_module(TESTS[name])
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))  # after the import: test modules pin 1
    tic = time.process_time()
    checks = module.trained_checks(workdir, seed)
    doc = {"capability": torch.backends.cpu.get_cpu_capability(), "threads": torch.get_num_threads(),
           "cpu_s": time.process_time() - tic, "checks": [{**asdict(c), "margin": c.margin, "passed": c.passed}
                                                      for c in checks]}
    print(MARKER + json.dumps(doc), flush=True)
    return 0


def run_setting(name: str, capability: str, threads: int, seed: int, workdir: Path) -> dict:
    """One subprocess: test ``name`` under ``capability`` x ``threads``; its marker document, or an error."""
    # PASSIVE: idle OpenMP threads sleep instead of spinning, which on a loaded machine costs several
    # times the CPU; it changes no result (the work split is the same).
    env = {**os.environ, "ATEN_CPU_CAPABILITY": capability, "OMP_NUM_THREADS": str(threads),
           "MKL_NUM_THREADS": str(threads), "OPENBLAS_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE"}
    shutil.rmtree(workdir, ignore_errors=True)
    workdir.mkdir(parents=True)
    done = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", name, "--seed", str(seed),
                           "--workdir", str(workdir)], cwd=REPO, env=env, capture_output=True, text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith(MARKER)]
    if done.returncode != 0 or not lines:
        return {"error": f"exit {done.returncode}: {done.stderr.strip()[-1500:]}"}
    shutil.rmtree(workdir, ignore_errors=True)
    return json.loads(lines[-1][len(MARKER):])


def table_rows(name: str, capability: str, threads: int, seed: int, doc: dict) -> list[list[str]]:
    """Markdown cells for one setting's document: one row per check (or one error row)."""
    setting = f"{capability} x {threads}"
    if "error" in doc:
        return [[name, setting, str(seed), "ERROR", "", "", "", "no", doc["error"].splitlines()[-1][:80]]]
    used = f"{doc['capability']}, {doc['threads']} thr, {doc['cpu_s']:.0f} CPU s"
    return [[name, setting, str(seed), c["name"], f"{c['value']:.4g}", f"{'>' if c['above'] else '<'} {c['bound']:g}",
             f"{c['margin']:+.4g}", "yes" if c["passed"] else "NO", used] for c in doc["checks"]]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tests", default=",".join(TESTS), help=f"comma-separated, of {', '.join(TESTS)}")
    parser.add_argument("--capabilities", default=",".join(CAPABILITIES), help="ATEN_CPU_CAPABILITY values")
    parser.add_argument("--threads", default=",".join(map(str, THREADS)), help="OMP_NUM_THREADS values")
    parser.add_argument("--seeds", default="0", help="comma-separated; the tests use seed 0")
    parser.add_argument("--workdir", type=Path, default=None, help="scratch folder (default: a temporary one)")
    parser.add_argument("--json", type=Path, default=None, help="also write every document here")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        return run_child(args.child, args.workdir, args.seed)
    names = [n for n in args.tests.split(",") if n]
    unknown = [n for n in names if n not in TESTS]
    if unknown:
        parser.error(f"unknown test(s) {unknown}; known: {', '.join(TESTS)}")
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="trained-matrix-"))
    header = ["test", "ATEN_CPU_CAPABILITY x threads", "seed", "figure", "value", "bound", "margin", "pass",
              "ran as"]
    rows: list[list[str]] = []
    documents: list[dict] = []
    print("| " + " | ".join(header) + " |\n|" + "---|" * len(header), flush=True)
    for name in names:
        for capability in args.capabilities.split(","):
            for threads in (int(t) for t in args.threads.split(",")):
                for seed in (int(s) for s in args.seeds.split(",")):
                    scratch = workdir / f"{name}-{capability}-{threads}-{seed}"
                    doc = run_setting(name, capability, threads, seed, scratch)
                    documents.append({"test": name, "setting": [capability, threads], "seed": seed, **doc})
                    for row in table_rows(name, capability, threads, seed, doc):
                        rows.append(row)
                        print("| " + " | ".join(row) + " |", flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(documents, indent=1))
    failed = [r for r in rows if r[7] != "yes"]
    print(f"\n{len(rows) - len(failed)} of {len(rows)} figures within their bounds", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
