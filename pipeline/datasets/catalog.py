"""Which adapters exist, and opening one: the one place that names the production datasets.

An adapter is one `AdapterEntry` of `ADAPTERS`: its `dataset.name`, what it reads, the index files its
constructor reads, and the function that opens it (a few lines here, which import the adapter's
module only when it is opened). A caller that knows more datasets passes its own list, e.g.
`superflow-pipeline` adds the synthetic world's entry (`superflow.synth.datasets.SYNTHETIC`).

An adapter is opened once per process and kept while its index files are unchanged (reading the
tables of the full nuScenes takes seconds); the cache key holds the (size, mtime_ns) of those files,
so a long-lived worker (a dask distributed cluster, a test session) never serves tables that have
since been repaired.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.pipeline.datasets.waymo.options import WaymoOptions
from superflow.schemas.errors import ConfigError



@dataclass(frozen=True)
class AdapterOptions:
    """What an opener gets: the dataset settings an adapter may use (`dataset.*`, docs/CONFIG.md).

    Attributes:
        dataroot: the dataset's root folder.
        version: a table folder (nuScenes) or "" where the dataset has none.
        num_sweeps: previous sweeps each record lists (0: none).
        scenes: only these scene names (empty: all).
        split: the dataset's own split name ("" : every scene).
        label_config: the learning map to use instead of the dataset's default: a packaged label config
            of that dataset by name, or a YAML file (`superflow.pipeline.datasets.label_config`); "" for
            the default.
        waymo: `dataset.waymo` (the Waymo adapter's returns and LiDARs; others ignore it).
    """

    dataroot: str
    version: str = ""
    num_sweeps: int = 0
    scenes: tuple[str, ...] = ()
    split: str = ""
    label_config: str = ""
    waymo: WaymoOptions = WaymoOptions()


# open(options) -> the adapter; ConfigError for a setting the dataset does not have.
Opener = Callable[[AdapterOptions], DatasetAdapter]


@dataclass(frozen=True)
class AdapterEntry:
    """One adapter: its `dataset.name`, what it reads, the index files its constructor reads (globs under
    the dataroot, `{version}` standing for `dataset.version`: when one of them changes, a cached adapter
    is opened again) and the module-level function that opens it."""

    name: str
    description: str
    index_files: tuple[str, ...]
    open: Opener


def no_label_config(options: AdapterOptions, dataset: str) -> None:
    """ConfigError when `dataset.label_config` is set for a dataset with one fixed learning map."""
    if options.label_config:
        raise ConfigError(f"dataset.label_config={options.label_config!r}: {dataset} has one learning map; "
                          "leave dataset.label_config empty")


def _open_scribblekitti(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.scribblekitti.adapter import ScribbleKittiAdapter

    return ScribbleKittiAdapter(options.dataroot, split=options.split, scenes=options.scenes,
                                label_config=options.label_config)


def _open_semanticposs(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.semanticposs.adapter import SemanticPossAdapter

    return SemanticPossAdapter(options.dataroot, split=options.split, scenes=options.scenes,
                               label_config=options.label_config)


def _open_semanticstf(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.semanticstf.adapter import SemanticStfAdapter

    return SemanticStfAdapter(options.dataroot, split=options.split, scenes=options.scenes,
                              label_config=options.label_config)


# Index files reached through a folder only that dataset has (ScribbleKITTI's scribbles/, SemanticPOSS's
# tag/), so that a plain SemanticKITTI root matches none of them (`layout_hint`): `..` climbs back to the
# sequence files the constructor reads.
_SCRIBBLE_INDEX = tuple(f"{top}sequences/*/scribbles{rest}" for top in ("", "dataset/")
                        for rest in ("", "/../../*/calib.txt", "/../../*/poses.txt", "/../../*/times.txt"))
_POSS_INDEX = tuple(f"{top}sequences/*/tag{rest}" for top in ("", "dataset/") for rest in ("", "/../velodyne"))
_STF_INDEX = tuple(f"{top}{split}/{folder}" for top in ("", "SemanticSTF/") for split in ("train", "val", "test")
                   for folder in ("velodyne", "labels"))


def _open_nuscenes(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.nuscenes.adapter import NuScenesAdapter

    if options.split:
        raise ConfigError(f"dataset.split={options.split!r}: nuScenes splits are scene lists; give them as "
                          "dataset.scenes=[...] (docs/CONFIG.md) and leave dataset.split empty")
    no_label_config(options, "nuScenes-lidarseg")
    return NuScenesAdapter(options.dataroot, options.version, num_sweeps=options.num_sweeps, scenes=options.scenes)


def _open_semantickitti(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.semantickitti.adapter import SemanticKittiAdapter

    no_label_config(options, "SemanticKITTI")
    return SemanticKittiAdapter(options.dataroot, split=options.split, scenes=options.scenes)


# --- RELLIS-3D, SynLiDAR, DAPS-3D, Synth4D (issue 18): camera-free scans layouts -------------------------------
# `dataset.version` picks a dataset's release folder (DAPS-1 or DAPS-2; Synth4D's sensor set), as it picks
# nuScenes' table folder; left at the pipeline's default (nuScenes' v1.0-trainval, what every run carries
# when no --version is given) it means the dataset's own default release.
PIPELINE_DEFAULT_VERSION = "v1.0-trainval"


def release_choice(options: AdapterOptions, releases: Sequence[str], dataset: str) -> str:
    """The release `dataset.version` names among `releases` (the first when it is "" or the default)."""
    if options.version in ("", PIPELINE_DEFAULT_VERSION):
        return releases[0]
    if options.version not in releases:
        raise ConfigError(f"dataset.version={options.version!r}: {dataset} has the releases {list(releases)} "
                          f"(default {releases[0]}); pass one of them with --version")
    return options.version


def _open_rellis3d(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.rellis3d.adapter import Rellis3dAdapter

    return Rellis3dAdapter(options.dataroot, split=options.split, scenes=options.scenes,
                           label_config=options.label_config)


def _open_synlidar(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.synlidar.adapter import SynLidarAdapter

    return SynLidarAdapter(options.dataroot, split=options.split, scenes=options.scenes,
                           label_config=options.label_config)


def _open_daps3d(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.daps3d.adapter import RELEASES, Daps3dAdapter

    return Daps3dAdapter(options.dataroot, release=release_choice(options, RELEASES, "DAPS-3D"), split=options.split,
                         scenes=options.scenes, label_config=options.label_config)


def _open_synth4d(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.synth4d.adapter import SENSOR_SETS, Synth4dAdapter

    return Synth4dAdapter(options.dataroot, sensor_set=release_choice(options, tuple(SENSOR_SETS), "Synth4D"),
                          split=options.split, scenes=options.scenes, label_config=options.label_config)


def _open_waymo(options: AdapterOptions) -> DatasetAdapter:
    from superflow.pipeline.datasets.waymo.adapter import WaymoAdapter

    return WaymoAdapter(options.dataroot, split=options.split, num_sweeps=options.num_sweeps, scenes=options.scenes,
                        label_config=options.label_config, options=options.waymo)


ADAPTERS: tuple[AdapterEntry, ...] = (
    AdapterEntry("nuscenes", "nuScenes v1.0 tables + lidarseg (the synthetic world is written in this format too)",
                 ("{version}/*.json",), _open_nuscenes),
    AdapterEntry("semantickitti", "SemanticKITTI sequences (velodyne, labels, calib, poses, times); camera-free",
                 ("sequences/*/calib.txt", "sequences/*/poses.txt", "sequences/*/times.txt",
                  "dataset/sequences/*/calib.txt", "dataset/sequences/*/poses.txt", "dataset/sequences/*/times.txt"),
                 _open_semantickitti),
    # kitti-family (issue 18): ScribbleKITTI, SemanticPOSS, SemanticSTF
    AdapterEntry("scribblekitti", "ScribbleKITTI: SemanticKITTI sequences with scribbles/ in the train sequences; "
                 "camera-free", _SCRIBBLE_INDEX, _open_scribblekitti),
    AdapterEntry("semanticposs", "SemanticPOSS sequences (velodyne, labels, tag); camera-free", _POSS_INDEX,
                 _open_semanticposs),
    AdapterEntry("semanticstf", "SemanticSTF split folders {train,val,test}/{velodyne,labels}; camera-free",
                 _STF_INDEX, _open_semanticstf),
    # --- RELLIS-3D, SynLiDAR, DAPS-3D, Synth4D (issue 18) ---
    AdapterEntry("rellis3d", "RELLIS-3D sequences (Ouster os1_cloud_node_kitti_bin + labels, poses, pt_*.lst); "
                 "camera-free", ("pt_*.lst", "*/poses.txt", "*/calib.txt", "*/os1_cloud_node_kitti_bin",
                                 "*/os1_cloud_node_semantickitti_label_id"), _open_rellis3d),
    AdapterEntry("synlidar", "SynLiDAR sequences (NN/velodyne, NN/labels); camera-free",
                 ("[0-9][0-9]/velodyne", "[0-9][0-9]/labels"), _open_synlidar),
    AdapterEntry("daps3d", "DAPS-3D (daps-1/ or daps-2/: data/NN/clouds, data/NN/labels); camera-free",
                 tuple(f"{folder}data/*/{sub}" for folder in ("", "daps-1/", "daps1/", "daps-2/", "daps2/")
                       for sub in ("clouds", "labels")), _open_daps3d),
    AdapterEntry("synth4d", "Synth4D (kitti_synth/ or nuscenes_synth/: <Town>/velodyne/*.npy, labels; splits/); "
                 "camera-free", ("kitti_synth/*/velodyne", "kitti_synth/*/labels", "nuscenes_synth/*/velodyne",
                                 "nuscenes_synth/*/labels", "splits/*/*.pkl"), _open_synth4d),
    AdapterEntry("waymo", "Waymo Open Dataset v2 Parquet components (a split folder, or the bucket's level above "
                 "training/ and validation/); five cameras", ("vehicle_pose/*.parquet", "lidar_segmentation/*.parquet",
                 "*/vehicle_pose/*.parquet", "*/lidar_segmentation/*.parquet"), _open_waymo),
)


def adapter_names(adapters: Sequence[AdapterEntry] = ADAPTERS) -> tuple[str, ...]:
    """The `dataset.name`s of `adapters`, in order (what `--dataset` accepts)."""
    return tuple(entry.name for entry in adapters)


def adapter_entry(name: str, adapters: Sequence[AdapterEntry] = ADAPTERS) -> AdapterEntry:
    """The entry called `name`; ConfigError listing the known names otherwise."""
    for entry in adapters:
        if entry.name == name:
            return entry
    raise ConfigError(f"unknown dataset {name!r}; known datasets: {', '.join(adapter_names(adapters))}")


def index_signature(entry: AdapterEntry, dataroot: str, version: str) -> tuple[tuple[str, int, int], ...]:
    """(file, size, mtime_ns) of the index files of `entry` under `dataroot`."""
    out = []
    root = Path(dataroot)
    try:
        for pattern in entry.index_files:
            for path in sorted(root.glob(pattern.format(version=version))):
                st = path.stat()
                out.append((str(path.relative_to(root)), int(st.st_size), int(st.st_mtime_ns)))
    except (OSError, ValueError, NotImplementedError):  # NotImplementedError: "{version}/..." with no version
        return ()  # the adapter itself says what is wrong with the folder
    return tuple(out)


def open_adapter(entry: AdapterEntry, dataroot: str, version: str, *, num_sweeps: int = 0,
                 scenes: tuple[str, ...] = (), split: str = "", label_config: str = "",
                 adapters: Sequence[AdapterEntry] = (), waymo: WaymoOptions = WaymoOptions()) -> DatasetAdapter:
    """The adapter of `entry` over `dataroot` (cached per process while its index files are unchanged).

    `adapters`: the other datasets the caller knows; when `dataroot` is not an `entry` dataset, the error
    also names those whose layout the folder has (`layout_hint`).

    Raises:
        ConfigError: a setting the dataset does not have.
        DatasetError: the folder is not such a dataset (the adapter's message names what is missing).
    """
    options = AdapterOptions(dataroot, version, num_sweeps, tuple(scenes), split, label_config, waymo)
    try:
        return _open(entry, options, index_signature(entry, dataroot, version))
    except DatasetError as error:
        hint = layout_hint(entry, dataroot, version, adapters)
        if not hint:
            raise
        raise type(error)(f"{error}; {hint}") from error


def layout_hint(entry: AdapterEntry, dataroot: str, version: str, adapters: Sequence[AdapterEntry]) -> str:
    """"the folder looks like X (--dataset x)" for the other entries of `adapters` whose index files
    exist under `dataroot`, or "" (none, or `entry`'s own index files are there)."""
    if index_signature(entry, dataroot, version):
        return ""
    others = [other for other in adapters if other.name != entry.name and index_signature(other, dataroot, version)]
    if not others:
        return ""
    names = ", ".join(f"{other.name} ({other.description})" for other in others)
    return f"{dataroot} looks like another dataset instead: {names}; pass --dataset {others[0].name}"


@functools.lru_cache(maxsize=4)
def _open(entry: AdapterEntry, options: AdapterOptions, signature: Any) -> DatasetAdapter:
    return entry.open(options)
