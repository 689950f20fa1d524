"""The ScribbleKITTI adapter (DATASETS.md section 3, FORMATS.md section 1): a SemanticKITTI root whose
train sequences also hold `scribbles/`.

Layout (the official one, ouenal/scribblekitti README): `sequences/NN/{velodyne/XXXXXX.bin,
labels/XXXXXX.label, scribbles/XXXXXX.label, calib.txt, poses.txt, times.txt}`. The files are
SemanticKITTI's formats (float32 x, y, z, remission; one uint32 word per point, raw SemanticKITTI id
in the lower 16 bits), so everything is read by the KITTI layout's code; what is ScribbleKITTI's own:

- **labels by split** (the official loader): a train sequence (00-07, 09, 10) is read from
  `scribbles/` (about 8 % of its points labelled, the rest 0 = ignore), never from the dense `labels/`
  beside it; the validation sequence 08 from the dense `labels/`; the test sequences 11-21 have none.
  A train sequence without `scribbles/` is an error naming the folder: training on the dense labels
  instead would silently be another benchmark.
- the learning map is `scribblekitti.yaml` (the same 19 classes as SemanticKITTI);
- the name stored in the outputs is `scribblekitti`. Poses: SemanticKITTI's (calib.txt Tr, poses.txt).
Sensor: Velodyne HDL-64E, `BEAMS` = 64; a `.bin` stores no beam index (ring 0).
"""

from __future__ import annotations

from pathlib import Path

from superflow.pipeline.base.errors import DatasetError
from superflow.pipeline.datasets.kitti_layout.adapter import SequenceAdapter, select_sequences
from superflow.pipeline.datasets.kitti_layout.sequences import SequenceLayout, SequenceReader
from superflow.pipeline.datasets.label_config import resolve_label_config
from superflow.pipeline.datasets.semantickitti.constants import SPLITS
from superflow.pipeline.datasets.semantickitti.reader import kitti_layout

DATASET_NAME = "scribblekitti"
SCRIBBLES_DIR = "scribbles"
BEAMS = 64  # Velodyne HDL-64E
LABEL_CONFIGS = Path(__file__).parent
DEFAULT_LABEL_CONFIG = "scribblekitti"

SCRIBBLE_LAYOUT: SequenceLayout = kitti_layout(dataset=DATASET_NAME, title="ScribbleKITTI",
                                               label_dirs={sequence: SCRIBBLES_DIR for sequence in SPLITS["train"]})


class ScribbleKittiAdapter(SequenceAdapter):
    """The sequences of one ScribbleKITTI root (those of the official `split` -- train, valid, test --
    or of `scenes`, if given), with the learning map `label_config` names (default: scribblekitti)."""

    def __init__(self, dataroot: Path | str, *, split: str = "", scenes: tuple[str, ...] = (),
                 label_config: str = "") -> None:
        config = resolve_label_config(label_config, folder=LABEL_CONFIGS, default=DEFAULT_LABEL_CONFIG,
                                      dataset=DATASET_NAME)
        reader = SequenceReader(dataroot, SCRIBBLE_LAYOUT, learning_map=config.learning_map,
                                class_names=config.class_names)
        for sequence in select_sequences(reader, split, scenes):
            folder = reader.sequence_dir(sequence) / SCRIBBLE_LAYOUT.label_dir(sequence)
            if sequence in SPLITS["train"] and not folder.is_dir():
                raise DatasetError(
                    f"{folder} is missing: ScribbleKITTI's train sequences ({', '.join(SPLITS['train'])}) are read "
                    f"from sequences/NN/{SCRIBBLES_DIR}/ beside SemanticKITTI's labels/; extract the scribble "
                    "archive into this root (docs/datasets/scribblekitti.md)"
                )
        self.label_config = config
        super().__init__(reader, split=split, scenes=scenes)
