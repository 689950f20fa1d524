"""The trainer half of ``make demo``: pretrain briefly, linear-probe pretrained and random backbones,
evaluate both with and without temporal voting, and write the report.

The pipeline half (``superflow-pipeline demo``) makes the shards; the Makefile chains the two commands,
so nothing here imports `superflow.pipeline`. Sizes are tuned for a 2-core CPU (`DemoSettings`): a
1/4-width MinkUNet-18 on 0.2 m voxels, a few epochs of pretraining, linear probes on cached features
(augmentation off, so the frozen backbone runs once per scan). Both probes use the same architecture
and voxels; only the weights differ. Validation is the world's last scene.

Measured by ``make demo`` from a fresh clone on the 2-core machine, 2026-12-21 (the default world: 2
scenes x 40 keyframes at half the LiDAR azimuth resolution, ~17k points a scan): 9 min 43 s in all,
install included (8 min 25 s without; 11-13.5 min in the machine's slower phases); pretraining 200 steps
in 314 s (402 s when slower), each probe + evaluation ~40-57 s, each robustness block ~17-28 s;
linear probing mIoU 33.12 pretrained vs 11.73 random init (33.07 / 12.17 with temporal voting at
sigma 0.3 m).

Robustness block: both probes are also scored on four nuScenes-C corruptions at the moderate severity
(`DEMO_CORRUPTIONS`: fog, beam missing, crosstalk, cross-sensor; cheap to make, and each hits the
model differently: ghost points near the sensor, lost rings, scattered noise, a sparser sensor),
with CE against the random-init probe (the reference, so its own mCE is 100) and RR against each
probe's clean score; mCE and mRR are over those four. Crosstalk's moderate share (0.04) is our
choice (`superflow.trainer.robustness.table`). Cost, measured 2026-12-17 on the default demo world's
validation scene (40 scans, 675,661 points) with a random-init probe, on the 2-core machine under
heavy load from other jobs: 195 s for one probe's four corruptions against 126 s for its clean
evaluate with the sigma sweep, which the README times at 19 s on a quiet machine; so about
19 x 195 / 126 = 29 s a probe, ~60 s for the block.

The output says which teacher the backbone was pretrained against: with the random-init demo teacher
(no image weights can be downloaded here) the pretrained row shows what the losses learn from the
(semantic) superpixels and the point clouds, not a paper result.
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from superflow.schemas.config import resolve_config
from superflow.trainer.downstream.config import DownstreamConfig
from superflow.trainer.downstream.evaluate import DEFAULT_SIGMA, EvalResult, evaluate_model
from superflow.trainer.downstream.model import DEMO_TEACHER
from superflow.trainer.report import build_report
from superflow.trainer.downstream.train import train_downstream
from superflow.trainer.errors import TrainerError
from superflow.trainer.robustness.evaluate import RobustnessResult, evaluate_robustness
from superflow.trainer.robustness.table import describe_entries
from superflow.trainer.settings import PretrainConfig

logger = logging.getLogger(__name__)

SWEEP = (0.1, 0.2, 0.3, 0.5, 1.0)
BACKBONE = ("model.backbone=minkunet18", "model.width_scale=0.25", "model.voxel_size=0.2")
PRETRAIN = (
    *BACKBONE, "model.embed_dim=32", "data.batch_size=2", "data.num_workers=0", "data.shuffle_buffer=8",
    "run.log_every=10",
)
PROBE = (
    *BACKBONE, "run.cache_features=true", "run.log_every=50", "data.augment.rotate_z=false",
    "data.augment.flip_x=false", "data.augment.flip_y=false", "data.augment.scale=false",
)
RUNS = ("superflow-pp", "lp-random", "lp-pretrained", "report")
DEMO_CORRUPTIONS: tuple[tuple[str, str], ...] = (
    ("fog", "moderate"), ("beam_missing", "moderate"), ("crosstalk", "moderate"), ("cross_sensor", "moderate"),
)


@dataclass(frozen=True)
class DemoSettings:
    """What the demo runs: pretraining epochs, probe epochs and any extra ``key=value`` overrides."""

    pretrain_epochs: int = 5
    probe_epochs: int = 100
    pretrain_overrides: tuple[str, ...] = ()
    probe_overrides: tuple[str, ...] = ()
    progress: bool = True
    sweep: tuple[float, ...] = field(default=SWEEP)
    robustness: tuple[tuple[str, str], ...] = field(default=DEMO_CORRUPTIONS)


@dataclass(frozen=True)
class DemoResult:
    """The demo's numbers: evaluations, the report table, timings (s) and the pretraining teacher."""

    random: EvalResult
    pretrained: EvalResult
    table: str
    seconds: dict[str, float]
    teacher: str
    report_dir: Path
    robustness: dict[str, RobustnessResult] = field(default_factory=dict)

    @property
    def margin(self) -> float:
        """Pretrained minus random-init linear-probing mIoU, in points (without voting)."""
        return 100.0 * (self.pretrained.miou - self.random.miou)


def run_trainer_demo(data_dir: Path, workdir: Path, settings: DemoSettings = DemoSettings(), *,
                     fresh: bool = False) -> DemoResult:
    """Run the trainer half of the demo on the shards in ``data_dir``; outputs go under ``workdir``."""
    from superflow.trainer.pretrain.loop import pretrain  # the loop pulls in DDP and the loader

    workdir = Path(workdir)
    _prepare(workdir, fresh)
    seconds: dict[str, float] = {}
    tic = time.perf_counter()
    config = resolve_config(PretrainConfig, None, (*PRETRAIN, f"optim.epochs={settings.pretrain_epochs}",
                                                   f"run.progress={settings.progress}", *settings.pretrain_overrides))
    result = pretrain(config, data_dir, workdir / "superflow-pp")
    seconds["pretrain"] = time.perf_counter() - tic
    probe = resolve_config(DownstreamConfig, None, (*PROBE, f"optim.epochs={settings.probe_epochs}",
                                                    f"run.progress={settings.progress}", *settings.probe_overrides))
    evaluations: dict[str, EvalResult] = {}
    teacher = ""
    for name, init in (("lp-random", "random"), ("lp-pretrained", str(result.backbone))):
        tic = time.perf_counter()
        trained = train_downstream(probe, data_dir, workdir / name, mode="linear_probe", init=init)
        seconds[f"{name} train"] = time.perf_counter() - tic
        teacher = trained.init.teacher or teacher
        tic = time.perf_counter()
        evaluations[name] = evaluate_model(trained.model_path, data_dir, sigma=DEFAULT_SIGMA, sweep=settings.sweep)
        seconds[f"{name} evaluate"] = time.perf_counter() - tic
    robustness: dict[str, RobustnessResult] = {}
    if settings.robustness:
        for name in ("lp-random", "lp-pretrained"):  # the reference first: the pretrained run reads its scores
            tic = time.perf_counter()
            robustness[name] = evaluate_robustness(
                workdir / name, data_dir, settings.robustness, sigma=DEFAULT_SIGMA, clean=evaluations[name],
                reference=workdir / "lp-random")
            seconds[f"{name} robustness"] = time.perf_counter() - tic
    tic = time.perf_counter()
    report = build_report([workdir / "lp-random", workdir / "lp-pretrained"], workdir / "report")
    seconds["report"] = time.perf_counter() - tic
    return DemoResult(evaluations["lp-random"], evaluations["lp-pretrained"], report.text, seconds, teacher,
                      workdir / "report", robustness)


def _prepare(workdir: Path, fresh: bool) -> None:
    """Refuse to mix runs: earlier demo outputs are removed with ``fresh``, else they are an error."""
    existing = [workdir / name for name in RUNS if (workdir / name).exists()]
    if existing and not fresh:
        raise TrainerError(f"{workdir} holds earlier demo runs ({', '.join(p.name for p in existing)}); "
                           "pass --fresh to replace them, or another --workdir")
    for path in existing:
        shutil.rmtree(path)
    workdir.mkdir(parents=True, exist_ok=True)


def format_demo(result: DemoResult) -> str:
    """The demo's closing text: the table, the margin, the sigma sweep, the teacher note and timings."""
    lines = ["", result.table.rstrip(), ""]
    lines.append(f"linear probing: pretrained {100 * result.pretrained.miou:.2f} vs random init "
                 f"{100 * result.random.miou:.2f} mIoU ({result.margin:+.2f} points, without voting)")
    for name, scores in (("pretrained", result.pretrained), ("random init", result.random)):
        sweep = ", ".join(f"{s:g} m {100 * m:.2f}" for s, m in sorted(scores.sweep.items()))
        lines.append(f"temporal voting sweep, {name} (sigma: mIoU): no voting {100 * scores.miou:.2f}, {sweep}")
    lines.extend(_robustness_lines(result))
    if result.teacher == DEMO_TEACHER:
        lines.append(f"teacher: {DEMO_TEACHER}, the random-init DEMO teacher (no image weights here): the pretrained "
                     "row measures what the losses learn from the superpixels and point clouds, not a paper result")
    else:
        lines.append(f"teacher: {result.teacher}")
    lines.append("time: " + ", ".join(f"{k} {v:.0f} s" for k, v in result.seconds.items())
                 + f"; trainer total {sum(result.seconds.values()):.0f} s")
    lines.append(f"report: {result.report_dir}")
    return "\n".join(lines)


def _robustness_lines(result: DemoResult) -> list[str]:
    """The robustness block's summary: mCE / mRR of both probes and each corruption's mIoU."""
    pretrained, random = result.robustness.get("lp-pretrained"), result.robustness.get("lp-random")
    if pretrained is None or random is None:
        return []

    def pair(scores: RobustnessResult, key: str) -> str:
        values = [getattr(scores.scores[mode], key) if mode in scores.scores else None
                  for mode in ("without_voting", "with_voting")]
        return " / ".join("—" if v is None else f"{100 * v:.2f}" for v in values)

    lines = [f"robustness ({describe_entries(list(pretrained.results))}; CE reference: the random-init probe; "
             "without / with voting): pretrained mCE " + pair(pretrained, "mce") + ", mRR " + pair(pretrained, "mrr")
             + "; random init (the reference) mCE " + pair(random, "mce") + ", mRR " + pair(random, "mrr")]
    cells = [f"{name.replace('_', ' ')} {100 * pretrained.results[(name, level)][0]:.2f} vs "
             f"{100 * random.results[(name, level)][0]:.2f}" for name, level in pretrained.results]
    lines.append("robustness mIoU, pretrained vs random init (without voting): " + ", ".join(cells))
    return lines
