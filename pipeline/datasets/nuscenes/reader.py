"""The nuScenes adapter: v1.0 tables in, `KeyframeRecord`s out, without the devkit.

Works for any dataroot/version laid out as nuScenes is (v1.0-trainval, v1.0-mini, the synthetic world).
Tables are loaded and indexed by token once (`tables.py`); building a record is O(cameras + sweeps).

Transform chain of a camera (the devkit's `map_pointcloud_to_image`, composed in float64):
    cam_from_lidar = cam_from_ego(cam) @ ego_from_global(cam t) @ global_from_ego(lidar t) @ ego_from_lidar
Transform chain of a sweep (the devkit's `from_file_multisweep`):
    lidar_from_sweep = lidar_from_ego(key) @ ego_from_global(key t) @ global_from_ego(sweep t) @ ego_from_sweep
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superflow.pipeline.datasets.nuscenes.inputs import SampleInputs, sample_inputs
from superflow.pipeline.datasets.nuscenes.io import read_points, resolve_in_dataroot
from superflow.pipeline.datasets.nuscenes.labels import CLASS_NAMES_16, labels16_from_raw, labels16_lut
from superflow.pipeline.datasets.nuscenes.tables import NuScenesTables, Record, load_tables
from superflow.pipeline.base.errors import CalibrationError, DatasetError, MissingRecordError
from superflow.pipeline.base.geometry import invert_transform, rotation_from_quaternion, transform_from, transform_points
from superflow.pipeline.base.records import CameraFrame, KeyframeRecord, SweepFrame

logger = logging.getLogger(__name__)

DATASET_NAME = "nuscenes"
LIDAR_CHANNEL = "LIDAR_TOP"
# The usual nuScenes camera order (clockwise from the front), as SLidR lists it; others follow sorted.
CAMERA_ORDER = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT")


@dataclass(frozen=True)
class SceneInfo:
    """One row of scene.json, with its keyframes counted by following the sample links."""

    token: str
    name: str
    description: str
    sample_tokens: tuple[str, ...]  # keyframes in time order


class NuScenesReader:
    """Reads one nuScenes dataroot/version into the project's records.

    Args:
        dataroot: folder holding `<version>/` (the tables), `samples/`, `sweeps/`, `lidarseg/`.
        version: e.g. "v1.0-trainval", "v1.0-mini".
        n_sweeps: how many previous LiDAR sweeps each record carries (0 = none).
        lidar_channel: the LiDAR whose keyframes are the records.
        camera_channels: the cameras to attach (default: every camera of the sample).

    Raises:
        MissingTableError: a table is missing (the dataroot or version may be wrong).
    """

    def __init__(
        self,
        dataroot: Path | str,
        version: str,
        *,
        n_sweeps: int = 0,
        lidar_channel: str = LIDAR_CHANNEL,
        camera_channels: Sequence[str] | None = None,
    ) -> None:
        if n_sweeps < 0:
            raise ValueError(f"n_sweeps must be >= 0, got {n_sweeps}")
        self.dataroot = Path(dataroot).absolute()
        self.version = version
        self.n_sweeps = int(n_sweeps)
        self.lidar_channel = lidar_channel
        self.camera_channels = None if camera_channels is None else tuple(camera_channels)
        self._tables: NuScenesTables = load_tables(self.dataroot, version)
        self._scenes = _index_scenes(self._tables)
        self._scene_by_name = {s.name: s for s in self._scenes}
        self._lut: np.ndarray | None = None

    # ----- scenes and records -------------------------------------------------------------------
    @property
    def class_names(self) -> tuple[str, ...]:
        """Names of the 16-class labels, indexed by label (entry 0 is "ignore")."""
        return CLASS_NAMES_16

    def scenes(self) -> tuple[SceneInfo, ...]:
        """Every scene of the version, sorted by name."""
        return self._scenes

    def keyframes(self, scene_names: Iterable[str] | None = None) -> Iterator[KeyframeRecord]:
        """The keyframes of the named scenes (all by default), scene by scene, each in time order.

        Raises:
            MissingRecordError: a scene name is not in scene.json.
        """
        if scene_names is None:
            selected = list(self._scenes)
        else:
            selected = []
            for name in scene_names:
                if name not in self._scene_by_name:
                    known = ", ".join(sorted(self._scene_by_name)[:5])
                    raise MissingRecordError(
                        f"scene {name!r} is not in {self._tables.table_root / 'scene.json'} (first known: {known})"
                    )
                selected.append(self._scene_by_name[name])
        for scene in selected:
            for token in scene.sample_tokens:
                yield self.keyframe(token)

    def keyframe(self, sample_token: str) -> KeyframeRecord:
        """The record of one keyframe; no array is loaded.

        Raises:
            MissingRecordError: the sample, its LiDAR sample_data, a pose or a calibration is missing.
            CalibrationError: a rotation is not a unit quaternion (the message names the record).
            PathOutsideDatarootError: a filename climbs out of the dataroot.
            DatasetError: a row lacks a field or holds a value of the wrong type (say, a NaN timestamp).
        """
        try:
            return self._keyframe(sample_token)
        except DatasetError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            # A malformed row is a record-level problem like any other: it must quarantine the sample,
            # not reach the engine as a crash.
            raise DatasetError(
                f"the table rows of sample {sample_token} are malformed ({type(e).__name__}: {e}); "
                f"repair them in {self._tables.table_root}"
            ) from e

    def inputs(self, sample_token: str) -> SampleInputs:
        """The table rows and data files `keyframe(sample_token)` reads; never raises for bad rows."""
        return sample_inputs(self._tables, self.dataroot, sample_token, n_sweeps=self.n_sweeps,
                             lidar_channel=self.lidar_channel)

    @property
    def categories(self) -> list[Record]:
        """The rows of category.json (what `labels16` maps through)."""
        return self._tables.category

    def _keyframe(self, sample_token: str) -> KeyframeRecord:
        t = self._tables
        sample = t.get("sample", sample_token)
        if sample_token in t.key_data_errors:
            raise MissingRecordError(f"sample {sample_token}: {t.key_data_errors[sample_token]}")
        lidar_token = t.key_data[sample_token].get(self.lidar_channel)
        if lidar_token is None:
            raise MissingRecordError(f"sample {sample_token} has no keyframe sample_data for {self.lidar_channel}")
        lidar_sd = t.sample_data[lidar_token]
        global_from_lidar = self._global_from_sensor(lidar_sd)
        scene = t.get("scene", sample["scene_token"], referrer=f"sample {sample_token}")
        seg = t.lidarseg_by_sd.get(lidar_token)
        prev_token, next_token = sample["prev"], sample["next"]
        return KeyframeRecord(
            dataset=DATASET_NAME,
            scene_token=scene["token"],
            scene_name=scene["name"],
            sample_token=sample_token,
            lidar_token=lidar_token,
            timestamp_us=int(lidar_sd["timestamp"]),
            lidar_path=self._path("sample_data", lidar_sd),
            lidarseg_path=None if seg is None else self._path("lidarseg", seg),
            global_from_lidar=global_from_lidar,
            cameras=self._cameras(sample_token, global_from_lidar),
            sweeps=self._sweeps(lidar_sd, global_from_lidar),
            prev_sample_token=prev_token,
            next_sample_token=next_token,
            prev_timestamp_us=self._sample_time(prev_token, sample_token),
            next_timestamp_us=self._sample_time(next_token, sample_token),
        )

    # ----- labels -------------------------------------------------------------------------------
    def labels16(self, raw: np.ndarray) -> np.ndarray:
        """Map (N,) uint8 raw lidarseg indices to (N,) uint8 16-class labels (0 = ignore), by category name."""
        if self._lut is None:
            self._lut = labels16_lut(self._tables.category)
        return labels16_from_raw(raw, self._lut)

    # ----- internals ----------------------------------------------------------------------------
    def _path(self, table: str, row: Record) -> Path:
        return resolve_in_dataroot(self.dataroot, row["filename"], table=table, token=row["token"])

    def _sample_time(self, token: str, referrer: str) -> int:
        """A neighbouring keyframe's time; 0 (absent) when there is none or its row is bad: a bad
        neighbour is a missing neighbour, not a reason to lose this keyframe too."""
        row = self._tables.sample.get(token) if token else None
        try:
            return int(row["timestamp"]) if row is not None else 0
        except (KeyError, TypeError, ValueError):
            logger.debug("sample %s (a neighbour of %s) has no valid timestamp", token, referrer)
            return 0

    def _rigid(self, table: str, token: str, referrer: str) -> np.ndarray:
        """`global_from_ego` of an ego_pose or `ego_from_sensor` of a calibrated_sensor, checked."""
        row = self._tables.get(table, token, referrer=referrer)
        try:
            rotation = rotation_from_quaternion(row["rotation"])
            translation = np.asarray(row["translation"], dtype=np.float64)
            if translation.shape != (3,) or not np.all(np.isfinite(translation)):
                raise CalibrationError(f"translation {row['translation']!r} is not 3 finite numbers")
        except CalibrationError as e:
            raise CalibrationError(f"{table} {token} (used by {referrer}): {e}") from e
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(
                f"{table} {token} (used by {referrer}) has no valid rotation/translation: {e}"
            ) from e
        return transform_from(rotation, translation)

    def _global_from_sensor(self, sd: Record) -> np.ndarray:
        referrer = f"sample_data {sd['token']}"
        global_from_ego = self._rigid("ego_pose", sd["ego_pose_token"], referrer)
        ego_from_sensor = self._rigid("calibrated_sensor", sd["calibrated_sensor_token"], referrer)
        return global_from_ego @ ego_from_sensor

    def _intrinsics(self, cs_token: str, referrer: str) -> np.ndarray:
        row = self._tables.get("calibrated_sensor", cs_token, referrer=referrer)
        try:
            k = np.asarray(row["camera_intrinsic"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as e:
            raise CalibrationError(f"calibrated_sensor {cs_token} (used by {referrer}) has no camera_intrinsic") from e
        if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise CalibrationError(
                f"calibrated_sensor {cs_token} (used by {referrer}): camera_intrinsic {row['camera_intrinsic']!r} "
                "is not a 3x3 pinhole matrix with positive focal lengths"
            )
        return k

    def _camera_channels(self, sample_token: str) -> list[str]:
        present = [
            ch for ch, sd_token in self._tables.key_data[sample_token].items()
            if self._tables.modality_of[self._tables.sample_data[sd_token]["calibrated_sensor_token"]] == "camera"
        ]
        if self.camera_channels is not None:
            missing = [ch for ch in self.camera_channels if ch not in present]
            if missing:
                raise MissingRecordError(f"sample {sample_token} has no keyframe image for cameras {missing}")
            return list(self.camera_channels)
        rank = {ch: i for i, ch in enumerate(CAMERA_ORDER)}
        return sorted(present, key=lambda ch: (rank.get(ch, len(rank)), ch))

    def _cameras(self, sample_token: str, global_from_lidar: np.ndarray) -> tuple[CameraFrame, ...]:
        frames = []
        for channel in self._camera_channels(sample_token):
            sd = self._tables.sample_data[self._tables.key_data[sample_token][channel]]
            referrer = f"sample_data {sd['token']}"
            cam_from_global = invert_transform(self._global_from_sensor(sd))
            frames.append(
                CameraFrame(
                    channel=channel,
                    sample_data_token=sd["token"],
                    image_path=self._path("sample_data", sd),
                    width=int(sd["width"]),
                    height=int(sd["height"]),
                    timestamp_us=int(sd["timestamp"]),
                    intrinsics=self._intrinsics(sd["calibrated_sensor_token"], referrer),
                    cam_from_lidar=cam_from_global @ global_from_lidar,
                )
            )
        return tuple(frames)

    def _sweeps(self, key_sd: Record, global_from_lidar: np.ndarray) -> tuple[SweepFrame, ...]:
        """Previous sweeps, nearest first, following `prev` as `from_file_multisweep` does.

        Like the devkit we do not stop at the previous keyframe: its LiDAR is a sweep like any other.
        The `prev` links end at the scene's first sweep, so sweeps never cross scenes.
        """
        lidar_from_global = invert_transform(global_from_lidar)
        sweeps = []
        sd = key_sd
        while len(sweeps) < self.n_sweeps and sd["prev"]:
            sd = self._tables.get("sample_data", sd["prev"], referrer=f"sample_data {sd['token']} (prev)")
            lag_us = int(key_sd["timestamp"]) - int(sd["timestamp"])
            if lag_us < 0:
                raise DatasetError(f"sample_data {sd['token']} is a prev sweep of {key_sd['token']} but is later")
            sweeps.append(
                SweepFrame(
                    sample_data_token=sd["token"],
                    path=self._path("sample_data", sd),
                    timestamp_us=int(sd["timestamp"]),
                    time_lag_s=lag_us * 1e-6,
                    lidar_from_sweep=lidar_from_global @ self._global_from_sensor(sd),
                )
            )
        return tuple(sweeps)


def _index_scenes(tables: NuScenesTables) -> tuple[SceneInfo, ...]:
    """Every scene with its keyframes in time order, found by following the sample `next` links."""
    scenes = []
    names: set[str] = set()
    for token, row in tables.scene.items():
        if row["name"] in names:
            raise DatasetError(f"scene name {row['name']!r} appears twice in {tables.table_root / 'scene.json'}")
        names.add(row["name"])
        samples: list[str] = []
        current = row["first_sample_token"]
        while current:
            sample = tables.get("sample", current, referrer=f"scene {token}")
            # A cycle in corrupt links would loop forever; a scene cannot hold more samples than exist.
            if sample["scene_token"] != token or len(samples) >= len(tables.sample):
                raise DatasetError(f"the sample links of scene {row['name']} ({token}) are broken at sample {current}")
            samples.append(current)
            current = sample["next"]
        scenes.append(SceneInfo(token=token, name=row["name"], description=row.get("description", ""),
                                sample_tokens=tuple(samples)))
    return tuple(sorted(scenes, key=lambda s: s.name))


def multisweep_points(record: KeyframeRecord, *, min_distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The keyframe cloud and its sweeps, all in the keyframe's LiDAR frame.

    Args:
        record: a keyframe with the sweeps it was read with.
        min_distance: drop points with |x| < d and |y| < d in their own sensor frame (the devkit's
            `remove_close` box, which removes returns from the ego vehicle); 0 keeps every point.

    Returns:
        points: (M, 3) float64 xyz in the keyframe LiDAR frame; keyframe points first, then each
            sweep, nearest first (the devkit's order).
        time_lag: (M,) float32 seconds, keyframe time - sweep time (0 for keyframe points).

    Raises:
        DataFileError: a LiDAR file is missing or corrupt.
    """
    parts = [(np.eye(4), record.lidar_path, 0.0)] + [(s.lidar_from_sweep, s.path, s.time_lag_s) for s in record.sweeps]
    clouds, lags = [], []
    for lidar_from_sweep, path, lag in parts:
        xyz = read_points(path)[:, :3]
        keep = ~((np.abs(xyz[:, 0]) < min_distance) & (np.abs(xyz[:, 1]) < min_distance))
        clouds.append(transform_points(lidar_from_sweep, xyz[keep]))
        lags.append(np.full(int(keep.sum()), lag, dtype=np.float32))
    return np.concatenate(clouds, axis=0), np.concatenate(lags)
