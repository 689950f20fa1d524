"""SegFormer's vocabulary: the 19 Cityscapes classes, and what each is in the nuScenes-16 benchmark.

The Cityscapes-trained SegFormer checkpoints (e.g. nvidia/segformer-b0-finetuned-cityscapes-1024-1024)
name their 19 outputs as below in `config.id2label`. The map follows the nuScenes lidarseg class
definitions: poles, signs, lights, walls and fences are "manmade" (nuScenes' barrier is the
temporary road barrier); sky and train (no nuScenes class) are ignored; a rider is ignored too,
because nuScenes puts riders inside their bicycle or motorcycle, and Cityscapes does not say which.
"""

from __future__ import annotations

from superflow.pipeline.base.errors import ExportError
from superflow.pipeline.superpixels.onnx_sidecar import IGNORE

CITYSCAPES_TO_NUSCENES: tuple[tuple[str, str], ...] = (
    ("road", "driveable_surface"),
    ("sidewalk", "sidewalk"),
    ("building", "manmade"),
    ("wall", "manmade"),
    ("fence", "manmade"),
    ("pole", "manmade"),
    ("traffic light", "manmade"),
    ("traffic sign", "manmade"),
    ("vegetation", "vegetation"),
    ("terrain", "terrain"),
    ("sky", IGNORE),
    ("person", "pedestrian"),
    ("rider", IGNORE),
    ("car", "car"),
    ("truck", "truck"),
    ("bus", "bus"),
    ("train", IGNORE),
    ("motorcycle", "motorcycle"),
    ("bicycle", "bicycle"),
)
CITYSCAPES_CLASSES: tuple[str, ...] = tuple(name for name, _ in CITYSCAPES_TO_NUSCENES)


def _normalise(name: str) -> str:
    return " ".join(name.lower().replace("_", " ").replace("-", " ").split())


def cityscapes_classes(vocabulary: tuple[str, ...], source: str) -> tuple[str, ...]:
    """The nuScenes-16 class (or "ignore") of each entry of a Cityscapes-19 vocabulary.

    Args:
        vocabulary: the model's label names in output-channel order (`config.id2label`).
        source: the weights' folder or hub id, named in the error.

    Raises:
        ExportError: the vocabulary is not the Cityscapes-19 one (another dataset's checkpoint).
    """
    table = dict(CITYSCAPES_TO_NUSCENES)
    names = tuple(_normalise(v) for v in vocabulary)
    if sorted(names) != sorted(table):
        raise ExportError(
            f"{source}: its {len(names)} labels ({', '.join(names[:6])}{', ...' if len(names) > 6 else ''}) are "
            f"not the Cityscapes-19 classes; only Cityscapes-trained SegFormer checkpoints have a table to "
            "nuScenes-16 (superflow/pipeline/vfm/labels.py); use such a checkpoint or --arch clipseg"
        )
    return tuple(table[n] for n in names)
