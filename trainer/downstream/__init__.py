"""Downstream semantic segmentation: linear probing, fine-tuning, evaluation (with temporal voting), reports.

Modules, in the order data flows through them:

* `scans`: the reader of labelled scans in a pipeline shard folder or a ``superflow.scans`` folder;
* `selection`: validation scenes and the label-fraction split file;
* `config`: `DownstreamConfig` (defaults of the paper's protocol, Sec. 5.1);
* `model` / `checkpoint`: backbone + linear head, and ``<run>/model.pt``;
* `batching` / `train`: `train_downstream`, the one training loop of both modes;
* `evaluate`: `evaluate_model`, mIoU on every validation point with and without temporal voting.

`superflow.trainer.robustness` scores these models on corrupted scans; `superflow.trainer.report` turns
evaluated runs into the tables and figures, and `superflow.trainer.demo` runs the trainer half of
``make demo``: both use this package and `robustness`, so they sit above the two.

Nothing here imports `superflow.pipeline`: the two halves share only the shard schemas.
"""
