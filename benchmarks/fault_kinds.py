"""The input faults `faults.py` injects into a synthetic world, and which samples each must quarantine:
bad table rows, damaged or missing files, and special files in a data file's place (a FIFO for a camera
JPEG, a link to /dev/zero for a point file), which must be refused unread (no hang, no endless read).

Which keyframes use a row or a file is worked out here from the tables directly (not through the
pipeline's reader), so the soak's expectation does not come from the code it checks: a keyframe uses
its sample_data rows for every channel, the LiDAR's `num_sweeps` previous sweeps, the ego poses and
calibrated sensors of all of these, and the files they name plus its lidarseg file.
"""

from __future__ import annotations

import json
import os
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

NAN = float("nan")


@dataclass(frozen=True)
class Fault:
    kind: str
    target: str  # the row token or file path it breaks
    samples: frozenset[str]  # the keyframes that must be quarantined
    reason: str  # a part every such keyframe's reason must hold


@dataclass
class World:
    """The tables of a world, indexed, and where its files are."""

    root: Path
    version: str
    num_sweeps: int
    tables: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def load(self) -> World:
        for name in ("sample", "sample_data", "ego_pose", "calibrated_sensor", "lidarseg", "sensor"):
            self.tables[name] = json.loads(self.table_path(name).read_text())
        return self

    def table_path(self, name: str) -> Path:
        return self.root / self.version / f"{name}.json"

    def save(self, name: str) -> None:
        self.table_path(name).write_text(json.dumps(self.tables[name]))

    def by_token(self, name: str) -> dict[str, dict[str, Any]]:
        return {r["token"]: r for r in self.tables[name]}

    def usage(self) -> dict[str, set[str]]:
        """Row token or file path -> the keyframes whose records use it."""
        sd = self.by_token("sample_data")
        lidar_cs = {r["token"] for r in self.tables["calibrated_sensor"]
                    if self.by_token("sensor")[r["sensor_token"]]["channel"] == "LIDAR_TOP"}
        seg = {r["sample_data_token"]: r for r in self.tables["lidarseg"]}
        used: dict[str, set[str]] = {}
        for row in self.tables["sample_data"]:
            if not row["is_key_frame"]:
                continue
            chain = [row]
            if row["calibrated_sensor_token"] in lidar_cs:
                while len(chain) <= self.num_sweeps and chain[-1]["prev"]:
                    chain.append(sd[chain[-1]["prev"]])
                if row["token"] in seg:
                    used.setdefault(str(self.root / seg[row["token"]]["filename"]), set()).add(row["sample_token"])
            for link in chain:
                for key in (link["token"], link["ego_pose_token"], link["calibrated_sensor_token"],
                            str(self.root / link["filename"])):
                    used.setdefault(key, set()).add(row["sample_token"])
        return used


def _row_fault(world: World, rng: random.Random, kind: str, used: dict[str, set[str]]) -> Fault:
    table = next((t for t in ("calibrated_sensor", "ego_pose") if kind.startswith(t)), "sample_data")
    key = {"calibrated_sensor": "calibrated_sensor_token", "ego_pose": "ego_pose_token"}.get(table, "token")
    sd = rng.choice([r for r in world.tables["sample_data"] if r["token"] in used and r[key] in used])
    row = world.by_token(table)[sd[key]]
    token = row["token"]
    if kind.endswith("nan_rotation"):
        row["rotation"][rng.randrange(4)] = NAN
    elif kind.endswith("non_unit"):
        row["rotation"] = [2.0 * v for v in row["rotation"]]
    elif kind.endswith("nan_translation"):
        row["translation"][rng.randrange(3)] = NAN
    elif kind.endswith("_missing"):
        world.tables[table] = [r for r in world.tables[table] if r["token"] != token]
    elif kind == "filename_outside_dataroot":
        row["filename"] = "../" * 3 + "etc/passwd"
    world.save(table)
    return Fault(kind, token, frozenset(used[token]), token)


def _file_fault(world: World, rng: random.Random, kind: str, used: dict[str, set[str]]) -> Fault:
    # Only rows and files no earlier fault touched (a row pointed outside the dataroot names no file here).
    sd = [r for r in world.tables["sample_data"] if r["token"] in used and str(world.root / r["filename"]) in used]
    if kind == "label_truncated":
        path = world.root / rng.choice([r for r in world.tables["lidarseg"] if str(world.root / r["filename"]) in used])["filename"]
    elif kind.startswith("image"):
        path = world.root / rng.choice([r for r in sd if r["fileformat"] == "jpg"])["filename"]
    elif kind.startswith("sweep"):
        path = world.root / rng.choice([r for r in sd if r["fileformat"] == "pcd" and not r["is_key_frame"]])["filename"]
    else:
        path = world.root / rng.choice([r for r in sd if r["fileformat"] == "pcd" and r["is_key_frame"]])["filename"]
    if world.root.resolve() not in path.resolve().parents:
        raise RuntimeError(f"refusing to damage {path}, which is outside the world {world.root}")
    if kind in SPECIAL_KINDS:
        return _special_file(kind, path, used)
    data = path.read_bytes()
    if kind == "sweep_missing":
        path.unlink()
    elif kind == "image_corrupt":
        path.write_bytes(data[:2] + bytes(rng.randrange(256) for _ in range(64)) + data[66:])  # header garbled
    elif kind == "points_nan":
        at = rng.randrange(len(data) // 4) * 4
        path.write_bytes(data[:at] + b"\x00\x00\xc0\x7f" + data[at + 4:])  # a float32 NaN
    else:  # truncated
        path.write_bytes(data[: max(1, len(data) // 2 + rng.choice([-7, 1, 3]))] if kind != "image_truncated"
                         else data[: len(data) // 2])
    return Fault(kind, str(path), frozenset(used[str(path)]), path.name)


def _special_file(kind: str, path: Path, used: dict[str, set[str]]) -> Fault:
    """A FIFO in the JPEG's place (a read would block forever), or a link to /dev/zero in the point
    file's (a read would never end): each must be one refused file, naming what it is."""
    path.unlink()
    if kind == "image_fifo":
        os.mkfifo(path)
        what = "a FIFO (named pipe)"
    else:
        path.symlink_to("/dev/zero")
        what = "a character device"
    return Fault(kind, str(path), frozenset(used[str(path)]), f"{path.name} is {what}, not a regular file")


def repair(backups: dict[Path, bytes]) -> None:
    """Every changed file gets its original bytes back (new mtimes, as a user's re-extraction gives);
    a FIFO or link in a file's place is removed first (writing would block, or go through the link)."""
    for path, data in backups.items():
        if path.is_symlink() or (path.exists() and not path.is_file()):
            path.unlink()
        if not path.is_file() or path.read_bytes() != data:
            path.write_bytes(data)


ROW_KINDS = ("calibrated_sensor_nan_rotation", "calibrated_sensor_non_unit", "calibrated_sensor_missing",
             "ego_pose_nan_rotation",
             "ego_pose_non_unit", "ego_pose_nan_translation", "ego_pose_missing", "filename_outside_dataroot")
FILE_KINDS = ("points_truncated", "points_nan", "label_truncated", "image_truncated", "image_corrupt",
              "sweep_missing", "sweep_truncated", "image_fifo", "points_dev_zero")
SPECIAL_KINDS = ("image_fifo", "points_dev_zero")
# A calibrated_sensor row is used by every keyframe of its scene: drawn less often, or few samples survive.
WEIGHTS = {"calibrated_sensor_nan_rotation": 0.25, "calibrated_sensor_non_unit": 0.25, "calibrated_sensor_missing": 0.25}


def inject(world: World, rng: random.Random, kinds: list[str]) -> list[Fault]:
    """One fault of each of `kinds`, each on a row or file no other fault touched."""
    faults: list[Fault] = []
    touched: set[str] = set()
    for kind in kinds:
        used = {k: v for k, v in world.usage().items() if k not in touched}
        fault = (_row_fault if kind in ROW_KINDS else _file_fault)(world, rng, kind, used)
        touched.add(fault.target)
        faults.append(fault)
    return faults
