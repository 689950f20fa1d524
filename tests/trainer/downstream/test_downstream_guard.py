"""The guard of the demo's claim: a pretrained backbone beats a random one under linear probing.

The real pipeline makes semantic shards (``superpixels.backend=synthetic_gt``) of a 2-scene tiny world;
then `run_trainer_demo` (the trainer half of ``make demo``, at a smaller size) pretrains, linear-probes
the pretrained and a random-init backbone of the same architecture, and scores both on the held-out
scene. Tests may import both halves; only library code may not.

The margin is a trained figure, so its bound must hold on any CPU (issue 16). The random-init row
reproduces across machines (only a linear head trains, on fixed features); the pretrained row does not:
hundreds of steps amplify the last-bit differences of other kernels, so another machine's run is in
effect another draw of the pretraining, as another seed is. Issue 16's failure (margin 2.87 against a
bound of 4.0 on another 2-core machine; +1.67 here under ``ATEN_CPU_CAPABILITY=default``) was such a
draw. So the settings and the bound come from the spread over seeds and the kernel x thread matrix
(`benchmarks/trained_tests_matrix.py --tests guard`), not from one run.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from superflow.pipeline.dag import RunOptions
from superflow.pipeline.run.preprocess import run_preprocess
from superflow.pipeline.run.settings import PipelineConfig
from superflow.synth.config import SynthConfig
from superflow.synth.datasets import ALL_ADAPTERS, SYNTHETIC
from superflow.synth.generate import generate_world
from superflow.schemas.config import resolve_config
from superflow.trainer.demo import DemoResult, DemoSettings, format_demo, run_trainer_demo
from tests.trained_checks import TrainedCheck, assert_checks

# Measured (issue 16; pretrained minus random-init mIoU in points, one thread, AVX-512, seeds 0-4): the
# old 12 pretraining epochs with 60-epoch probes gave 4.4 / 8.8 / 6.5 / 2.7 / 7.3 (and 1.7 under
# ATEN_CPU_CAPABILITY=default): a bound of 4 failed one draw in three. 60 probe epochs underfit the
# pretrained features (the random-init row hardly moves: 11.6 -> 11.8 at 200); 200 epochs cost ~2 s
# more. 24 pretraining epochs (240 steps) with 200-epoch probes: 12.9 (60-epoch probe) / 12.7 / 16.2 /
# 7.1 / 15.9. The bound is under half the worst draw; a backbone whose pretraining does not learn
# (optim.lr=1e-9) scores within ~1 point of random init, so it still fails. With main's loss.normalize
# default point_mean (issue 16.4), seed 0 over the kernel x thread matrix (this file merged onto main
# e983e64): 15.96 default / 16.00 avx2 / 21.66 avx512 at one thread, 18.54 / 20.83 / 18.52 at two;
# 3.0 holds with room on either code, and may be raised once more point_mean seeds are measured.
GUARD_MARGIN = 3.0
GUARD_PRETRAIN_EPOCHS = 24
GUARD_PROBE_EPOCHS = 200


def write_guard_shards(root: Path) -> Path:
    """Shards with semantic superpixels of a world of 2 scenes x 5 keyframes (~5k points a sweep)."""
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


def guard_settings(seed: int = 0) -> DemoSettings:
    """The demo at the guard's size; ``seed`` seeds pretraining and both probes."""
    return DemoSettings(
        pretrain_epochs=GUARD_PRETRAIN_EPOCHS, probe_epochs=GUARD_PROBE_EPOCHS, progress=False, sweep=(),
        # No dense cloud (D2S off) and 0.3 m voxels: a third less compute; one sample per step, a higher lr.
        pretrain_overrides=("loss.d2s=false", "data.dense=false", "data.batch_size=1", "optim.lr=0.03",
                            "model.voxel_size=0.3", "run.device=cpu", f"run.seed={seed}"),
        probe_overrides=("model.voxel_size=0.3", "run.device=cpu", f"run.seed={seed}"),
    )


def guard_checks(result: DemoResult) -> list[TrainedCheck]:
    """The guarded figure: pretrained minus random-init linear-probing mIoU, without voting."""
    return [TrainedCheck("pretrained - random-init mIoU (points)", result.margin, GUARD_MARGIN, above=True)]


def trained_checks(workdir: Path, seed: int = 0) -> list[TrainedCheck]:
    """What the guard asserts, for `benchmarks/trained_tests_matrix.py` (at the caller's thread count)."""
    threads = torch.get_num_threads()
    shards = write_guard_shards(workdir)
    torch.set_num_threads(threads)  # the pipeline's in-process tasks pin one thread
    result = run_trainer_demo(shards, workdir / "demo", guard_settings(seed))
    return guard_checks(result)


@pytest.fixture(scope="module")
def semantic_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_guard_shards(tmp_path_factory.mktemp("guard"))


@pytest.mark.slow  # ~3 CPU-minutes on a 2-core machine: the pipeline, 240 pretraining steps, two probes
def test_pretrained_beats_random_init_under_linear_probing(semantic_shards: Path, tmp_path: Path) -> None:
    result = run_trainer_demo(semantic_shards, tmp_path / "demo", guard_settings())
    text = format_demo(result)
    assert result.teacher == "demo-random-init" and "random-init DEMO teacher" in text
    assert result.random.num_scans == result.pretrained.num_scans == 5  # the held-out scene
    assert_checks(guard_checks(result), text)
    assert "| Random init" in result.table and "| Pretrained: superflow-pp" in result.table
    assert (result.report_dir / "results.md").is_file()
