"""LaserMix semi-supervised fine-tuning with a mean teacher (`superflow-train semi`).

* `mixing`: the pitch-partition mix of a labelled and an unlabelled scan (pure functions);
* `teacher`: the EMA teacher, pseudo labels, the mean-teacher consistency term;
* `checkpoint`: the resumable checkpoints of a semi run;
* `train`: `train_semi`, the training loop (``model.pt`` holds the teacher).
"""

from __future__ import annotations

from superflow.trainer.semi.train import train_semi

__all__ = ["train_semi"]
