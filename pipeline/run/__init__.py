"""A pipeline run: the method wired onto the engine (`superflow.pipeline.dag`).

`graph.py` lists the stages of each output layout with their external inputs and sinks; `settings.py`
is the config; `dataset_inputs.py` and `model_inputs.py` read the dataset and build the networks on the
workers; `clusters.py` is the dataset-level step; `preprocess.py` (`run_preprocess`) runs it all.
"""
