"""The Waymo Open Dataset v2 adapter (Parquet components, read with pyarrow; no TensorFlow, no Waymo package).

`adapter.py` is the adapter; `segments.py` finds the segments and their frames; `reader.py` reads one
segment's components frame by frame through `parquet.py` (only the asked columns and row groups);
`range_image.py` is the official range-image-to-points conversion, `points.py` a frame's cloud from it;
`camera.py` the five cameras' projection model; `columns.py` the layout's names; `options.py`
`dataset.waymo`; `waymo.yaml` the 22-class learning map.
"""
