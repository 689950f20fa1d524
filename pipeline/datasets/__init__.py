"""Dataset adapters: the only modules that know a dataset's layout. Each yields `superflow.pipeline.base.records`.

The protocol is `adapter.py`; one sub-package per dataset (`nuscenes/`, `semantickitti/`, `waymo/`), each with its
`adapter.py`; `catalog.py` names them. A new dataset is one adapter and its catalog entry
(docs/ADDING_A_DATASET.md).
"""
