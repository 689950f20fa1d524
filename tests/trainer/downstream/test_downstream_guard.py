"""The guard of the demo's claim: a pretrained backbone beats a random one under linear probing.

The real pipeline makes semantic shards (``superpixels.backend=synthetic_gt``) of a 2-scene tiny world;
then `run_trainer_demo` (the trainer half of ``make demo``, at a smaller size) pretrains a few dozen
steps, linear-probes the pretrained and a random-init backbone of the same architecture, and scores
both on the held-out scene. Tests may import both halves; only library code may not.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.synth.config import SynthConfig
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC
from superflow.synth.generate import generate_world
from superflow.schemas.config import resolve_config
from superflow.trainer.demo import DemoSettings, format_demo, run_trainer_demo

# Measured (2-core CPU, one thread): linear probing 20.41 pretrained vs 11.63 random-init mIoU after 12
# epochs (120 steps, ~45 s); 16.74 vs 11.63 after 8. The margin asked for is under half the 12-epoch gap.
GUARD_MARGIN = 4.0
GUARD_PRETRAIN_EPOCHS = 12


@pytest.fixture(scope="module")
def semantic_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Shards with semantic superpixels of a world of 2 scenes x 5 keyframes (~5k points a sweep)."""
    root = tmp_path_factory.mktemp("guard")
    world = SynthConfig(out=root / "world", scenes=2, keyframes=5, image_width=192, image_height=108,
                        azimuth_steps=180)
    generate_world(world)
    config = resolve_config(PipelineConfig, None, [
        f"dataset.name={SYNTHETIC.name}", f"dataset.dataroot={world.out}", f"dataset.version={world.version}",
        "superpixels.backend=synthetic_gt",
    ])
    result = run_preprocess(config, root / "shards", RunOptions(scheduler="sync", progress=False), adapters=ALL_ADAPTERS)
    assert result.summary.ok
    return root / "shards"


def test_pretrained_beats_random_init_under_linear_probing(semantic_shards: Path, tmp_path: Path) -> None:
    settings = DemoSettings(
        pretrain_epochs=GUARD_PRETRAIN_EPOCHS, probe_epochs=60, progress=False, sweep=(),
        # No dense cloud (D2S off) and 0.3 m voxels: a third less compute; one sample per step, a higher lr.
        pretrain_overrides=("loss.d2s=false", "data.dense=false", "data.batch_size=1", "optim.lr=0.03",
                            "model.voxel_size=0.3", "run.device=cpu"),
        probe_overrides=("model.voxel_size=0.3", "run.device=cpu"),
    )
    result = run_trainer_demo(semantic_shards, tmp_path / "demo", settings)
    text = format_demo(result)
    assert result.teacher == "demo-random-init" and "random-init DEMO teacher" in text
    assert result.random.num_scans == result.pretrained.num_scans == 5  # the held-out scene
    assert result.margin > GUARD_MARGIN, text
    assert "| Random init" in result.table and "| Pretrained: superflow-pp" in result.table
    assert (result.report_dir / "results.md").is_file()
