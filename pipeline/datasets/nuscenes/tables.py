"""The nuScenes v1.0 JSON tables, loaded once and indexed by token (no devkit).

Only this package knows the nuScenes layout: `<dataroot>/<version>/<table>.json`, each a JSON list
of records with a `token` field. Indexes are plain dicts built in one pass, so every lookup the
reader makes is O(1).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.pipeline.base.errors import DatasetError, MissingRecordError, MissingTableError

logger = logging.getLogger(__name__)

Record = dict[str, Any]

# The tables the reader needs; `lidarseg` is optional (the test split and older releases lack it).
REQUIRED_TABLES = ("category", "sensor", "calibrated_sensor", "ego_pose", "scene", "sample", "sample_data")
OPTIONAL_TABLES = ("lidarseg",)


def load_table(table_root: Path, name: str) -> list[Record]:
    """Read one table file `<table_root>/<name>.json`.

    Returns:
        The list of records, as the JSON holds them.

    Raises:
        MissingTableError: the file is absent, is not valid JSON, or is not a list of records with tokens.
    """
    path = table_root / f"{name}.json"
    if not path.is_file():
        raise MissingTableError(
            f"nuScenes table {path} not found; check that the dataroot ({table_root.parent}) and the "
            f"version ({table_root.name}) are right"
        )
    try:
        with path.open("r", encoding="utf-8") as f:
            rows = json.load(f)
    except (OSError, ValueError) as e:
        raise MissingTableError(f"nuScenes table {path} cannot be read as JSON ({e}); re-extract it") from e
    if not isinstance(rows, list) or any(not isinstance(r, dict) or "token" not in r for r in rows):
        raise MissingTableError(f"nuScenes table {path} is not a JSON list of records with a 'token'; re-extract it")
    return rows


def index_by_token(rows: list[Record], table: str) -> dict[str, Record]:
    """A dict token -> record; a duplicated token is an error (a later row would silently win)."""
    out: dict[str, Record] = {}
    for row in rows:
        token = row["token"]
        if token in out:
            raise DatasetError(f"table {table}.json holds token {token} twice; the table is corrupt")
        out[token] = row
    return out


@dataclass(frozen=True)
class NuScenesTables:
    """The tables of one dataroot/version, each indexed by token, plus the reverse indexes the reader needs.

    `key_data[sample_token][channel]` is the token of that sample's keyframe sample_data for the
    channel; `channel_of[calibrated_sensor_token]` and `modality_of[...]` come from sensor.json;
    `lidarseg_by_sd[sample_data_token]` is the lidarseg record (empty when there is no lidarseg.json).
    `key_data_errors[sample_token]` says why a keyframe sample_data of that sample could not be
    indexed (its calibrated_sensor or sensor row is missing): the reader raises it for that sample only.
    """

    table_root: Path
    category: list[Record]
    calibrated_sensor: Mapping[str, Record]
    ego_pose: Mapping[str, Record]
    scene: Mapping[str, Record]
    sample: Mapping[str, Record]
    sample_data: Mapping[str, Record]
    lidarseg_by_sd: Mapping[str, Record]
    key_data: Mapping[str, Mapping[str, str]]
    key_data_errors: Mapping[str, str]  # sample token -> why one of its keyframe sample_data is unusable
    channel_of: Mapping[str, str]
    modality_of: Mapping[str, str]

    def get(self, table: str, token: str, *, referrer: str = "") -> Record:
        """The record `token` of `table`, or MissingRecordError naming the token (and who referred to it)."""
        rows: Mapping[str, Record] = getattr(self, table)
        row = rows.get(token)
        if row is None:
            via = f" (referenced by {referrer})" if referrer else ""
            raise MissingRecordError(
                f"{table} record {token!r}{via} is not in {self.table_root / (table + '.json')}; "
                "the tables are incomplete or from another version"
            )
        return row


def load_tables(dataroot: Path, version: str) -> NuScenesTables:
    """Load and index the tables of `<dataroot>/<version>`.

    Raises:
        MissingTableError: a required table is missing or unreadable.
    """
    table_root = Path(dataroot) / version
    if not table_root.is_dir():
        raise MissingTableError(
            f"nuScenes table folder {table_root} not found; check the dataroot ({dataroot}) and version ({version})"
        )
    raw = {name: load_table(table_root, name) for name in REQUIRED_TABLES}
    for name in OPTIONAL_TABLES:
        raw[name] = load_table(table_root, name) if (table_root / f"{name}.json").is_file() else []
    sensor = index_by_token(raw["sensor"], "sensor")
    calibrated = index_by_token(raw["calibrated_sensor"], "calibrated_sensor")
    sample = index_by_token(raw["sample"], "sample")
    sample_data = index_by_token(raw["sample_data"], "sample_data")
    channel_of, modality_of, sensor_errors = _sensors(calibrated, sensor, table_root)
    key_data, key_data_errors = _key_data(sample, sample_data, channel_of, sensor_errors, table_root)
    lidarseg_by_sd = {row["sample_data_token"]: row for row in raw["lidarseg"]}
    logger.info(
        "loaded nuScenes %s: %d scenes, %d samples, %d sample_data, %d lidarseg",
        table_root, len(raw["scene"]), len(sample), len(sample_data), len(lidarseg_by_sd),
    )
    return NuScenesTables(
        table_root=table_root,
        category=raw["category"],
        calibrated_sensor=calibrated,
        ego_pose=index_by_token(raw["ego_pose"], "ego_pose"),
        scene=index_by_token(raw["scene"], "scene"),
        sample=sample,
        sample_data=sample_data,
        lidarseg_by_sd=lidarseg_by_sd,
        key_data=key_data,
        key_data_errors=key_data_errors,
        channel_of=channel_of,
        modality_of=modality_of,
    )


def _sensors(calibrated: Mapping[str, Record], sensor: Mapping[str, Record], table_root: Path
             ) -> tuple[dict[str, str], dict[str, str], dict[str, str]]:
    """(channel_of, modality_of, sensor_errors) per calibrated_sensor token.

    A bad sensor or calibrated_sensor row is a record-level problem: the keyframes whose sample_data
    use it are quarantined (`key_data_errors`, raised by the reader for that sample), not the dataset.
    """
    channel_of: dict[str, str] = {}
    modality_of: dict[str, str] = {}
    sensor_errors: dict[str, str] = {}
    for cs_token, cs in calibrated.items():
        sensor_row = sensor.get(cs.get("sensor_token"))
        if sensor_row is None or "channel" not in sensor_row or "modality" not in sensor_row:
            sensor_errors[cs_token] = (f"sensor record {cs.get('sensor_token')!r} (referenced by calibrated_sensor "
                                       f"{cs_token}) is missing or malformed in {table_root / 'sensor.json'}")
            continue
        channel_of[cs_token] = sensor_row["channel"]
        modality_of[cs_token] = sensor_row["modality"]
    return channel_of, modality_of, sensor_errors


def _key_data(sample: Mapping[str, Record], sample_data: Mapping[str, Record], channel_of: Mapping[str, str],
              sensor_errors: Mapping[str, str], table_root: Path) -> tuple[dict[str, dict[str, str]], dict[str, str]]:
    """(key_data, key_data_errors): each sample's keyframe sample_data per channel, in one pass over
    sample_data as the devkit's reverse index does (a keyframe lookup is then O(1))."""
    key_data: dict[str, dict[str, str]] = {token: {} for token in sample}
    key_data_errors: dict[str, str] = {}
    for sd_token, sd in sample_data.items():
        if not sd.get("is_key_frame"):
            continue
        if sd.get("sample_token") not in key_data:
            logger.warning("sample_data %s names sample %r, which is not in %s: ignored", sd_token,
                           sd.get("sample_token"), table_root / "sample.json")
            continue
        cs_token = sd.get("calibrated_sensor_token")
        channel = channel_of.get(cs_token)
        if channel is None:
            key_data_errors.setdefault(sd["sample_token"], sensor_errors.get(cs_token) or (
                f"calibrated_sensor record {cs_token!r} (referenced by sample_data {sd_token}) "
                f"is not in {table_root / 'calibrated_sensor.json'}"))
            continue
        key_data[sd["sample_token"]][channel] = sd_token
    return key_data, key_data_errors
