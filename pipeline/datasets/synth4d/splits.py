"""Synth4D's split files: `splits/<sensor>/{training,validation}_split.pkl`, a pickled dict town -> frame ids
(DATASETS.md section 9: the released pickles hold only a dict of str keys and numpy integer arrays).

A pickle can run any code when loaded, so these are read with an unpickler that resolves only the numpy
globals an array needs (`_reconstruct`, `_frombuffer`, `ndarray`, `dtype`, `scalar`) and refuses every
other global; the result is then checked to be a dict of town names to integer ids.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from superflow.pipeline.base.errors import DataFileError, MissingTableError
from superflow.pipeline.datasets.files import TEXT_FILE_CAP, read_regular

SPLIT_FILES = {"train": "training_split.pkl", "validation": "validation_split.pkl"}  # GIPSO's phases
_NUMPY_GLOBALS = frozenset({
    (module, name)
    for module in ("numpy.core.multiarray", "numpy._core.multiarray", "numpy.core.numeric", "numpy._core.numeric",
                   "numpy")
    for name in ("_reconstruct", "_frombuffer", "ndarray", "dtype", "scalar")
})


class _ArraysOnly(pickle.Unpickler):
    """Resolves numpy's array globals and nothing else."""

    def find_class(self, module: str, name: str) -> object:
        if (module, name) in _NUMPY_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"global {module}.{name} is not allowed in a split file")


def read_split(path: Path) -> dict[str, tuple[int, ...]]:
    """town -> its frame ids (sorted, distinct) of one split pickle.

    Raises:
        MissingTableError: the file is missing, not such a pickle, or holds anything but a dict of town
            names to non-negative integer ids.
    """
    try:  # a FIFO or a device there is refused, never read
        data = _ArraysOnly(io.BytesIO(read_regular(path, max_bytes=TEXT_FILE_CAP, what="split file"))).load()
    except DataFileError as e:
        what = str(e).split("; ")[0]  # what is wrong, without read_regular's generic advice
        raise MissingTableError(f"{what}; put GIPSO's split pickles in {path.parent} or leave dataset.split "
                                "empty") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, ImportError) as e:
        raise MissingTableError(f"split file {path} is not a pickled dict of frame ids ({e})") from e
    if not isinstance(data, dict) or not data:
        raise MissingTableError(f"split file {path} holds {type(data).__name__}, not a dict town -> frame ids")
    out: dict[str, tuple[int, ...]] = {}
    for town, ids in data.items():
        array = np.asarray(ids)
        if not isinstance(town, str) or array.ndim != 1 or not np.issubdtype(array.dtype, np.integer) \
                or (array.size and array.min() < 0):
            raise MissingTableError(f"split file {path}: entry {town!r} is not a town name with a list of frame ids")
        out[town] = tuple(sorted(set(int(i) for i in array.tolist())))
    return out
