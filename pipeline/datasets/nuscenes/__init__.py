"""The nuScenes adapter (v1.0 tables, nuScenes-lidarseg labels), without the devkit.

`adapter.py` is the adapter; `reader.py` builds records from the tables (`tables.py`, `inputs.py`);
`io.py` reads the data files; `labels.py` maps the 32 raw categories to the 16 learning classes.
"""
