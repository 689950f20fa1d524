"""The pipeline's configuration: frozen dataclasses with defaults; YAML and `key=value` on top.

`superflow-pipeline run ... key=value` overrides any dotted key below, e.g.
`superpixels.backend=slic calibrate.dt_s=1.0 sweeps.num_sweeps=4 features.teacher.name=demo`.
Each stage's fingerprint covers only its own slice (see `superflow.pipeline.run.graph`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from superflow.pipeline.datasets.waymo.options import WaymoOptions
from superflow.pipeline.superpixels.settings import BACKEND_NAMES, SuperpixelConfig
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.schemas.errors import ConfigError

SUPERPIXEL_BACKENDS = BACKEND_NAMES  # every name `superpixels.backend` accepts
LAYOUTS = ("auto", "shards", "scans")


@dataclass(frozen=True)
class DatasetConfig:
    """Which dataset to read.

    Attributes:
        name: the adapter: "nuscenes" or "semantickitti" (`superflow.pipeline.datasets.catalog`), or
            with `superflow-pipeline`, "synthetic" (the synthetic world with its annotation maps; it
            reads as "nuscenes" too).
        dataroot: the dataset's root folder.
        version: the nuScenes table folder, e.g. v1.0-trainval, v1.0-mini; a dataset's release folder where
            it has several (DAPS-3D: daps-1 | daps-2, Synth4D: kitti_synth | nuscenes_synth; this default
            means their first); unused by the others.
        scenes: only these scene names (nuScenes scenes, SemanticKITTI sequences; empty: all).
        split: the dataset's own split, e.g. SemanticKITTI's "train" | "valid" | "test" (empty: every
            sequence; nuScenes takes scene lists in `scenes` instead).
        label_config: the learning map, for datasets that offer more than one: the name of one of the
            dataset's packaged label configs or a YAML file of the same form
            (`superflow.pipeline.datasets.label_config`; empty: the dataset's default).
        cameras: camera channels, in shard order; empty: every camera of the dataset, in its order
            (nuScenes: CAM_FRONT, CAM_FRONT_RIGHT, ... CAM_FRONT_LEFT; Waymo: FRONT, FRONT_LEFT, FRONT_RIGHT,
            SIDE_LEFT, SIDE_RIGHT), which the run's config.yaml then lists.
        waymo: Waymo only: which range-image returns and LiDARs become points.
    """

    name: str = "nuscenes"
    dataroot: str = "data/synthetic"
    version: str = "v1.0-trainval"
    scenes: tuple[str, ...] = ()
    split: str = ""
    label_config: str = ""
    cameras: tuple[str, ...] = ()
    waymo: WaymoOptions = WaymoOptions()


@dataclass(frozen=True)
class CalibrateConfig:
    """The temporal triplet each keyframe is paired with.

    Attributes:
        dt_s: the temporal span of the triplet (t - dt, t, t + dt), seconds; keyframes come every 0.5 s.
    """

    dt_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.dt_s > 0:  # NaN fails this too
            raise ConfigError(f"calibrate.dt_s must be > 0 seconds (keyframes come every 0.5 s), got {self.dt_s}")


@dataclass(frozen=True)
class UnifyConfig:
    """How superpixel ids are unified across the cameras.

    Attributes:
        view_consistency: semantic superpixels share one id space across the six views (Sec. 4.1);
            false keeps them per camera instance (the ablation's baseline).
    """

    view_consistency: bool = True


@dataclass(frozen=True)
class SweepsConfig:
    """The dense cloud of each keyframe.

    Attributes:
        num_sweeps: previous sweeps aggregated into the dense cloud (the paper's ablation: 2 is best).
    """

    num_sweeps: int = 2

    def __post_init__(self) -> None:
        if self.num_sweeps < 0:
            raise ConfigError(f"sweeps.num_sweeps must be >= 0 (previous sweeps per keyframe), got {self.num_sweeps}")


@dataclass(frozen=True)
class FeaturesConfig:
    """The frozen 2D teacher run once per image; its features are pooled per superpixel.

    Attributes:
        teacher: which teacher (default: the labelled random-init demo teacher, since no weights can
            be downloaded; point `teacher.name`/`teacher.checkpoint` at DINOv2 or ResNet-50 files).
        align_corners: the bilinear-upsampling convention of the 2D head (False = patch centres).
    """

    teacher: TeacherConfig = TeacherConfig(name="demo", input_size=(224, 448))
    align_corners: bool = False


@dataclass(frozen=True)
class UnitsConfig:
    """How the samples are cut into work units (one unit = one task, one shard).

    Attributes:
        max_samples: keyframes per work unit (a time-ordered chunk of one scene) and per shard.
        max_scans: the same for the scans layout (scans are light: fewer, larger groups).
    """

    max_samples: int = 40
    max_scans: int = 200


@dataclass(frozen=True)
class OutputConfig:
    """What the run writes.

    Attributes:
        layout: "shards" (training shards: needs cameras), "scans" (labelled camera-free scans for
            downstream training and evaluation), or "auto": shards when the dataset has cameras, else scans.
    """

    layout: str = "auto"

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ConfigError(f"output.layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")


@dataclass(frozen=True)
class PipelineConfig:
    """Everything a pipeline run computes from (how it runs, e.g. the scheduler, is not here)."""

    dataset: DatasetConfig = DatasetConfig()
    calibrate: CalibrateConfig = CalibrateConfig()
    superpixels: SuperpixelConfig = SuperpixelConfig()
    unify: UnifyConfig = UnifyConfig()
    sweeps: SweepsConfig = SweepsConfig()
    features: FeaturesConfig = FeaturesConfig()
    units: UnitsConfig = field(default_factory=UnitsConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        # Checked when the config is read, not when the superpixels stage first builds a backend.
        if self.superpixels.backend not in SUPERPIXEL_BACKENDS:
            raise ConfigError(f"unknown superpixels.backend {self.superpixels.backend!r}; "
                              f"known backends: {', '.join(SUPERPIXEL_BACKENDS)}")
