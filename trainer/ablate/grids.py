"""The paper's ablation grids (Sec. 5.4 and its tables), written as rows of the trainer's own switches,
and the named base settings (`PRESETS`).

Which setting each ablation varies, and where it lives:

* **components** (the component table: VC, D2S, ITL, CTL, TV switched on one by one). D2S, ITL and
  CTL are the trainer's `loss.*` switches (docs/LOSSES.md). View consistency (VC) is a *pipeline*
  setting (`unify.view_consistency`): the baseline row needs shards made with it off (`requires`;
  give them with ``--row-data baseline=DIR``). Temporal voting (TV) is an *evaluation* setting: the
  +TV row trains exactly what +CTL trains and is scored with voting, so the two share their cells.
* **sweeps** (the number of sweeps in the dense cloud of D2S). The pipeline stores ``sweeps.num_sweeps``
  previous sweeps with per-point time lags (docs/SHARDS.md, ``dense/time_lag_s``); the trainer keeps the
  K nearest (`data.max_dense_sweeps`). Rows asking for more sweeps than the shards hold need shards
  made with a larger ``sweeps.num_sweeps``. Peak memory of the pretraining is reported per cell.
* **timespan** (the temporal objectives' frames and Δt). One neighbour (the paper's two-frame row
  "0, -0.5 s") is `loss.temporal_neighbours=prev`; a larger Δt is the pipeline's ``calibrate.dt_s``,
  so those rows need their own shards.
* **teacher** (the 2D backbone): the features come from the pipeline, so every row needs shards made
  with its teacher (docs/FEATURES.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from superflow.schemas.errors import ConfigError
from superflow.trainer.ablate.grid import Grid, Row

# The SLidR-like baseline of `settings.py`: spatial contrast (Eq. 5) on the keyframe only.
SPATIAL_ONLY = ("loss.d2s=false", "data.dense=false", "loss.itl=false", "loss.ctl=false", "data.temporal=false")
WITH_D2S = ("loss.d2s=true", "data.dense=true", "loss.itl=false", "loss.ctl=false", "data.temporal=false")
WITH_ITL = ("loss.d2s=true", "data.dense=true", "loss.itl=true", "loss.ctl=false", "data.temporal=true")
EVERY_TERM = ("loss.d2s=true", "data.dense=true", "loss.itl=true", "loss.ctl=true", "data.temporal=true")
VC_ON, VC_OFF = "unify.view_consistency=true", "unify.view_consistency=false"
DT_HALF = "calibrate.dt_s=0.5"

COMPONENTS = Grid(
    name="components",
    description="the component table: view consistency, D2S, ITL, CTL and temporal voting switched on one by one",
    rows=(
        Row("baseline", "baseline (spatial contrast, no VC)", SPATIAL_ONLY, requires=(VC_OFF,)),
        Row("vc", "+VC", SPATIAL_ONLY, requires=(VC_ON,)),
        Row("d2s", "+VC +D2S", WITH_D2S, requires=(VC_ON,)),
        Row("itl", "+VC +D2S +ITL", WITH_ITL, requires=(VC_ON,)),
        Row("ctl", "+VC +D2S +ITL +CTL", EVERY_TERM, requires=(VC_ON,)),
        Row("tv", "+VC +D2S +ITL +CTL +TV", EVERY_TERM, requires=(VC_ON,), voting=True),
    ),
)

SWEEPS = Grid(
    name="sweeps",
    description="previous sweeps in the dense cloud of D2S (data.max_dense_sweeps), with peak memory",
    rows=tuple(Row(f"sweeps-{k}", f"{k}x sweeps", (*EVERY_TERM, f"data.max_dense_sweeps={k}")) for k in (1, 2, 5, 7)),
)

TIMESPAN = Grid(
    name="timespan",
    description="frames and time span of the temporal objectives (loss.temporal_neighbours, calibrate.dt_s)",
    rows=(
        Row("single-frame", "single frame", WITH_D2S, requires=(DT_HALF,)),
        Row("prev-0.5s", "0, -0.5 s", (*EVERY_TERM, "loss.temporal_neighbours=prev"), requires=(DT_HALF,)),
        Row("both-0.5s", "-0.5 s, 0, +0.5 s", EVERY_TERM, requires=(DT_HALF,)),
        *(Row(f"both-{dt}s", f"-{dt} s, 0, +{dt} s", EVERY_TERM, requires=(f"calibrate.dt_s={dt}",))
          for dt in ("1.0", "1.5", "2.0")),
    ),
)

_TEACHERS = (
    ("resnet50", "ResNet-50", "features.teacher.name=resnet50 with its checkpoint"),
    ("vit-s", "ViT-S/14", "features.teacher.name=dinov2_vits14 (or name=hf checkpoint=facebook/dinov2-small)"),
    ("vit-b", "ViT-B/14", "features.teacher.name=dinov2_vitb14 (or name=hf checkpoint=facebook/dinov2-base)"),
    ("vit-l", "ViT-L/14", "features.teacher.name=dinov2_vitl14 (or name=hf checkpoint=facebook/dinov2-large)"),
)
TEACHER = Grid(
    name="teacher",
    description="the frozen 2D teacher the features come from (every row needs shards made with its teacher)",
    rows=tuple(Row(name, label, EVERY_TERM, needs=f"shards made with {how}") for name, label, how in _TEACHERS),
)

GRIDS: dict[str, Grid] = {grid.name: grid for grid in (COMPONENTS, SWEEPS, TIMESPAN, TEACHER)}


@dataclass(frozen=True)
class Preset:
    """Base overrides of a named setting: pretraining, linear probing and fine-tuning."""

    pretrain: tuple[str, ...] = ()
    linear_probe: tuple[str, ...] = ()
    finetune: tuple[str, ...] = ()


def _demo_preset() -> Preset:
    from superflow.trainer.demo import BACKBONE, PRETRAIN, PROBE, DemoSettings

    settings = DemoSettings()
    return Preset(
        pretrain=(*PRETRAIN, f"optim.epochs={settings.pretrain_epochs}"),
        linear_probe=(*PROBE, f"optim.epochs={settings.probe_epochs}"),
        finetune=(*BACKBONE, f"optim.epochs={settings.probe_epochs}", "run.log_every=50"),
    )


def preset(name: str) -> Preset:
    """``"paper"``: the trainer's defaults (the paper's MinkUNet-34, 50 epochs, ...); ``"demo"``: the
    sizes of `superflow-train demo` (a 1/4-width MinkUNet-18 on 0.2 m voxels, 5 pretraining epochs,
    100-epoch probes), for the demo world on a CPU.

    Raises:
        ConfigError: an unknown name.
    """
    if name == "paper":
        return Preset()
    if name == "demo":
        return _demo_preset()
    raise ConfigError(f"unknown ablation preset {name!r}; known: ['demo', 'paper']")


def named_grid(name: str) -> Grid:
    """The named grid (`GRIDS`).

    Raises:
        ConfigError: an unknown name, listing the known ones.
    """
    if name not in GRIDS:
        raise ConfigError(f"unknown ablation grid {name!r}; known: {sorted(GRIDS)} (or a FILE.yaml)")
    return GRIDS[name]
