"""How stage outputs are laid out per sample, and back: plain dicts of arrays the engine can store.

Stage outputs are `{sample_token: {...}}` dicts of numpy arrays (see `superflow.pipeline.dag.codec`);
these helpers turn the project's dataclasses into such dicts and back, in one place.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from superflow.pipeline.stages.calibrate import Calibration
from superflow.pipeline.stages.project import PixelPairs
from superflow.pipeline.stages.unify import SuperpixelTable
from superflow.pipeline.superpixels.result import SuperpixelResult


def calibration_to_dict(cal: Calibration) -> dict[str, np.ndarray]:
    return {k: getattr(cal, k) for k in Calibration.__dataclass_fields__}


def calibration_from_dict(d: dict[str, Any]) -> Calibration:
    return Calibration(**{k: np.asarray(d[k]) for k in Calibration.__dataclass_fields__})


def _narrow(segments: np.ndarray) -> np.ndarray:
    # Superpixel maps dominate the intermediate outputs (read again by unify, sweeps and features, and
    # held in memory for a whole unit); SLIC's ~150 ids per image fit 8 bits.
    top = int(segments.max(initial=0))
    return segments.astype(np.uint8) if top < 256 else segments.astype(np.uint16) if top < 65536 else segments


def results_to_dict(results: list[SuperpixelResult]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "segments": [_narrow(r.segments) for r in results],
        "instance_area": [r.instance_area for r in results],
    }
    if results and results[0].class_map is not None:
        out["class_map"] = [r.class_map for r in results]
        out["segment_class"] = [r.segment_class for r in results]
    return out


def results_from_dict(d: dict[str, Any]) -> list[SuperpixelResult]:
    """The results `results_to_dict` stored; trusted (validated when the superpixels stage made them)."""
    class_maps = d.get("class_map") or [None] * len(d["segments"])
    segment_classes = d.get("segment_class") or [None] * len(d["segments"])
    return [
        SuperpixelResult.trusted(np.asarray(s), np.asarray(a, dtype=np.int64), class_map=c, segment_class=sc)
        for s, a, c, sc in zip(d["segments"], d["instance_area"], class_maps, segment_classes)
    ]


def pairs_to_dict(pairs: PixelPairs) -> dict[str, np.ndarray]:
    return {"point_index": pairs.point_index, "camera": pairs.camera, "uv": pairs.uv}


def pairs_from_dict(d: dict[str, Any]) -> PixelPairs:
    return PixelPairs(np.asarray(d["point_index"]), np.asarray(d["camera"]), np.asarray(d["uv"]))


def table_to_dict(table: SuperpixelTable) -> dict[str, Any]:
    return {"camera": table.camera, "class_id": table.class_id, "pixel_count": table.pixel_count,
            "image_offsets": table.image_offsets, "semantic": bool(table.semantic)}


def table_from_dict(d: dict[str, Any]) -> SuperpixelTable:
    return SuperpixelTable(np.asarray(d["camera"]), np.asarray(d["class_id"]), np.asarray(d["pixel_count"]),
                           np.asarray(d["image_offsets"]), bool(d["semantic"]))
