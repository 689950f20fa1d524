"""What an output folder looks like, so a reader given another folder says so instead of asking
for a stage re-run.

`superflow-pipeline run --out OUT` writes OUT/frames.parquet, OUT/manifest.parquet, OUT/config.yaml
and OUT/shards/ (`superflow-pipeline scans` writes OUT/scans/ instead of shards/); a folder with none
of the three files was not written by either (a common slip: passing OUT/shards).
"""

from __future__ import annotations

from pathlib import Path

from superflow.schemas.errors import ArtifactNotFoundError
from superflow.schemas.index_tables import FRAMES, MANIFEST

CONFIG_FILE = "config.yaml"
OUTPUT_FILES = (FRAMES.path, MANIFEST.path, CONFIG_FILE)


def require_output_folder(out: Path) -> None:
    """Raise ArtifactNotFoundError when `out` is not a pipeline output folder (none of OUTPUT_FILES).

    A folder holding some of them is an output, perhaps an interrupted one: the readers then name the
    missing artifact and the stage that writes it.
    """
    if not out.is_dir():
        raise ArtifactNotFoundError(f"{out}: no such output folder; write one with superflow-pipeline run --out {out}")
    if any((out / name).exists() for name in OUTPUT_FILES):
        return
    hint = ""
    for parent in out.absolute().parents:
        if (parent / FRAMES.path).is_file():
            hint = f" ({parent} is one: did you mean it?)"
            break
    raise ArtifactNotFoundError(
        f"{out} is not a pipeline output folder{hint}: an output folder is what superflow-pipeline run --out OUT "
        f"writes, with {', '.join(OUTPUT_FILES)} and shards/ (or scans/) in it; pass that folder"
    )
