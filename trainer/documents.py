"""The versioned JSON documents of a run folder: ``eval.json`` and ``robustness.json``.

Both open with ``format`` and ``format_version``, are published atomically (`atomic_write_json`) and are
refused on read when missing or of another format or version, with a message saying what to run.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from superflow.trainer.atomic import atomic_write_json
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunDocument:
    """One kind of document: its format id and version, its file name in a run folder, what it holds.

    Attributes:
        format: the ``format`` field, e.g. ``"superflow.eval"``.
        version: the ``format_version`` field this code writes and reads.
        file: the file name inside a run folder.
        holds: what the document is, for messages ("evaluation").
    """

    format: str
    version: int
    file: str
    holds: str

    def write(self, path: Path, body: Mapping[str, Any]) -> Path:
        """Write ``{"format", "format_version", **body}`` to ``path`` atomically; returns ``path``."""
        atomic_write_json({"format": self.format, "format_version": self.version, **body}, path)
        logger.info("wrote %s", path)
        return path

    def read(self, run_dir: str | os.PathLike[str], *, make: str | Callable[[], str],
             remake: str | Callable[[], str]) -> dict[str, Any]:
        """The document of ``run_dir``, format-checked.

        Args:
            run_dir: the run folder.
            make: what to run when the file is missing (or a function giving it, called only then).
            remake: what to run when it has another format or version (likewise).
        Raises:
            TrainerError: naming the file and saying which of the two to run.
        """
        path = Path(run_dir) / self.file
        if not path.is_file():
            raise TrainerError(f"{path}: no {self.holds}; {_text(make)}")
        document = json.loads(path.read_text(encoding="utf-8"))
        if document.get("format") != self.format or document.get("format_version") != self.version:
            raise TrainerError(f"{path}: not a {self.format} v{self.version} file; {_text(remake)}")
        return document


def _text(hint: str | Callable[[], str]) -> str:
    return hint if isinstance(hint, str) else hint()


EVAL = RunDocument("superflow.eval", 1, "eval.json", "evaluation")
ROBUSTNESS = RunDocument("superflow.robustness", 1, "robustness.json", "robustness evaluation")
