"""Image-to-LiDAR pretraining (`superflow-train pretrain`), SuperFlow++ paper Sec. 3.3 and 4.

Where the names live (import them from there):

* `pretrain(config, data_dir, run_dir, *, resume=False) -> PretrainResult` (loop.py);
* `export_backbone(checkpoint, out)` and `load_backbone(path) -> (MinkUNet, BackboneInfo)` (export.py:
  the file format downstream commands read);
* the objectives, one per equation (objectives.py), and the heads (heads.py).

Semantic shards for smoke runs, tests and benchmarks: `superflow.synth.semantic_shards`.

Configuration: `superflow.trainer.settings.PretrainConfig`.
"""
