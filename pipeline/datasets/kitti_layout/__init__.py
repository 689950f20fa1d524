"""What the datasets laid out like SemanticKITTI read the same way: `sequences/NN/` folders of
`XXXXXX.bin` scans and `XXXXXX.label` files, `calib.txt` / `poses.txt` / `times.txt`.

`io.py` reads the shared file formats (the `.label` word per point, calib, poses, times); `sequences.py`
indexes a `sequences/` root (which sequences, which scans, their poses and times, their label files)
for one dataset's `SequenceLayout`; `adapter.py` is the adapter the KITTI-layout datasets share
(SemanticKITTI, ScribbleKITTI, SemanticPOSS), each dataset's package adding what it alone has.
A dataset whose files only look alike (SemanticSTF: split folders, 5 floats a point, whole-value
labels) uses the readers of `io.py` it shares and nothing else.
"""
