"""Dataset adapters: the only modules that know a dataset's layout. Each yields `superflow.pipeline.records`.

One sub-package per dataset (`nuscenes/`); a new dataset is a new adapter and nothing else.
"""
