"""The ScribbleKITTI adapter: SemanticKITTI's sequences with scribble labels in the train sequences.

`adapter.py` is the adapter (the KITTI layout's, `superflow.pipeline.datasets.kitti_layout`, with
ScribbleKITTI's label folders); `scribblekitti.yaml` is its learning map (a label config).
"""
