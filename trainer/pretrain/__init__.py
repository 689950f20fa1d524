"""Image-to-LiDAR pretraining (`superflow-train pretrain`), SuperFlow++ paper Sec. 3.3 and 4.

Public API:

* `pretrain(config, data_dir, run_dir, *, resume=False) -> PretrainResult` (loop.py);
* `export_backbone(checkpoint, out)` and `load_backbone(path) -> (MinkUNet, BackboneInfo)` (export.py:
  the file format downstream commands read);
* the objectives, one per equation (objectives.py), and the heads (heads.py);
* `write_semantic_output` (synthetic.py): semantic shards for smoke runs, tests and benchmarks.

Configuration: `superflow.trainer.settings.PretrainConfig`.
"""

from superflow.trainer.pretrain.export import BackboneInfo, export_backbone, load_backbone
from superflow.trainer.pretrain.loop import PretrainResult, pretrain
from superflow.trainer.pretrain.synthetic import write_semantic_output

__all__ = ["BackboneInfo", "PretrainResult", "export_backbone", "load_backbone", "pretrain", "write_semantic_output"]
