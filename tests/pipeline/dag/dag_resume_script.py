"""Runs the toy pipeline into argv[1] with a local process pool (argv[2]: the scheduler, argv[3]: the
seconds each stage call sleeps); the resume test SIGKILLs it partway, the orphan test its driver alone.

A script rather than a function because a process pool (spawn) re-imports the main module: the run
must sit under `if __name__ == "__main__":`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dag_toy_stages import DATASET, ToyConfig, toy_graph, toy_units  # noqa: E402

from superflow.pipeline.dag import RunOptions, run_pipeline  # noqa: E402

RESUME_UNITS = toy_units(n_scenes=2, per_scene=6, max_samples=2)  # 6 units x 3 stages = 18 tasks
RESUME_CONFIG = ToyConfig(sleep_s=0.1)

if __name__ == "__main__":
    run_pipeline(
        toy_graph(),
        RESUME_UNITS,
        config=ToyConfig(sleep_s=float(sys.argv[3])) if len(sys.argv) > 3 else RESUME_CONFIG,
        out_dir=Path(sys.argv[1]),
        externals={"dataset": DATASET},
        options=RunOptions(scheduler=sys.argv[2] if len(sys.argv) > 2 else "processes", workers=2, progress=False),
    )
