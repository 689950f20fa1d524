"""The output-folder lock of a run: the project's one lock, `superflow.schemas.lock` (shared with the
trainer, which may not import the pipeline), re-exported here for the engine's callers."""

from superflow.schemas.lock import LOCK_FILE, LockOwner, acquire_lock, output_lock, release_lock

__all__ = ["LOCK_FILE", "LockOwner", "acquire_lock", "output_lock", "release_lock"]
