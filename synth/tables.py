"""Records of the nuScenes v1.0 tables, with the fields the devkit (1.2.0) reads.

Every token comes from `make_token(seed, ...)`, so the same seed gives byte-identical tables. Times are
integer microseconds, translations metres, rotations (w, x, y, z) quaternions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from superflow.synth.categories import (
    ATTRIBUTE_NAMES,
    CATEGORY_NAMES,
    VISIBILITY_LEVELS,
    category_description,
)
from superflow.synth.rig import LIDAR_CHANNEL, SensorRig
from superflow.synth.tokens import make_token
from superflow.synth.transforms import pose_record

Record = dict[str, Any]
TABLE_NAMES: tuple[str, ...] = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
                                "ego_pose", "log", "scene", "sample", "sample_data", "sample_annotation", "map",
                                "lidarseg")


def empty_tables() -> dict[str, list[Record]]:
    """One empty list per table, in the devkit's loading order."""
    return {name: [] for name in TABLE_NAMES}


def category_records(seed: int) -> list[Record]:
    """The 32 lidarseg categories with their raw `index`."""
    return [{"token": make_token(seed, "category", name), "name": name, "description": category_description(i), "index": i}
            for i, name in enumerate(CATEGORY_NAMES)]


def category_token(seed: int, raw_index: int) -> str:
    """Token of the category with a raw lidarseg index."""
    return make_token(seed, "category", CATEGORY_NAMES[raw_index])


def attribute_records(seed: int) -> list[Record]:
    """The eight nuScenes attributes."""
    return [{"token": attribute_token(seed, name), "name": name, "description": f"Synthetic attribute {name}."}
            for name in ATTRIBUTE_NAMES]


def attribute_token(seed: int, name: str) -> str:
    """Token of an attribute by name."""
    return make_token(seed, "attribute", name)


def visibility_records() -> list[Record]:
    """The four visibility bins (tokens "1".."4", as in nuScenes)."""
    return [{"token": token, "level": level, "description": text} for token, level, text in VISIBILITY_LEVELS]


def sensor_records(seed: int, rig: SensorRig) -> list[Record]:
    """One sensor per channel: LIDAR_TOP (lidar) and the six cameras (camera)."""
    records = [{"token": make_token(seed, "sensor", LIDAR_CHANNEL), "channel": LIDAR_CHANNEL, "modality": "lidar"}]
    records += [{"token": make_token(seed, "sensor", cam.channel), "channel": cam.channel, "modality": "camera"}
                for cam in rig.cameras]
    return records


def calibrated_sensor_records(seed: int, scene_index: int, rig: SensorRig) -> dict[str, Record]:
    """Per-scene calibration of every channel (nuScenes calibrates per log), keyed by channel."""
    records: dict[str, Record] = {}
    items = [(LIDAR_CHANNEL, rig.lidar.ego_from_lidar, [])]
    items += [(cam.channel, cam.ego_from_camera, cam.intrinsics.tolist()) for cam in rig.cameras]
    for channel, ego_from_sensor, intrinsic in items:
        translation, rotation = pose_record(ego_from_sensor)
        records[channel] = {"token": make_token(seed, "calibrated_sensor", scene_index, channel),
                            "sensor_token": make_token(seed, "sensor", channel), "translation": translation,
                            "rotation": rotation, "camera_intrinsic": intrinsic}
    return records


def ego_pose_record(token: str, timestamp: int, global_from_ego: np.ndarray) -> Record:
    """An ego pose at `timestamp` us."""
    translation, rotation = pose_record(global_from_ego)
    return {"token": token, "timestamp": timestamp, "rotation": rotation, "translation": translation}


def sample_data_record(token: str, *, sample_token: str, ego_pose_token: str, calibrated_sensor_token: str,
                       timestamp: int, fileformat: str, is_key_frame: bool, width: int, height: int,
                       filename: str) -> Record:
    """A sample_data row; prev/next are filled by `link`."""
    return {"token": token, "sample_token": sample_token, "ego_pose_token": ego_pose_token,
            "calibrated_sensor_token": calibrated_sensor_token, "timestamp": timestamp, "fileformat": fileformat,
            "is_key_frame": is_key_frame, "height": height, "width": width, "filename": filename, "prev": "", "next": ""}


def annotation_record(token: str, *, sample_token: str, instance_token: str, global_from_box: np.ndarray,
                      size_wlh: list[float], attribute_tokens: list[str], visibility_token: str,
                      num_lidar_pts: int) -> Record:
    """A sample_annotation row (box centre, size as width, length, height); prev/next filled by `link`."""
    translation, rotation = pose_record(global_from_box)
    return {"token": token, "sample_token": sample_token, "instance_token": instance_token,
            "visibility_token": visibility_token, "attribute_tokens": attribute_tokens, "translation": translation,
            "size": size_wlh, "rotation": rotation, "prev": "", "next": "", "num_lidar_pts": num_lidar_pts,
            "num_radar_pts": 0}


def link(records: list[Record]) -> None:
    """Set `prev`/`next` along `records`, which must be in time order (this mutates the new records)."""
    for earlier, later in zip(records, records[1:]):
        earlier["next"] = later["token"]
        later["prev"] = earlier["token"]


def visibility_token(num_lidar_pts: int) -> str:
    """A visibility bin from the point count (a proxy: the real bins come from camera annotators)."""
    return "4" if num_lidar_pts >= 20 else "3" if num_lidar_pts >= 8 else "2" if num_lidar_pts >= 3 else "1"
