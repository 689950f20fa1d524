"""The exception hierarchy shared by every SuperFlow package.

Every error the project raises on purpose derives from `SuperFlowError`, so a caller can catch the
project's errors without catching programming mistakes. Messages say what went wrong, on which file or
token, and what to do next.
"""

from __future__ import annotations


class SuperFlowError(Exception):
    """Base class of every error SuperFlow raises on purpose."""


class ConfigError(SuperFlowError):
    """A configuration key is unknown, has the wrong type, or an override cannot be parsed."""


class SchemaError(SuperFlowError):
    """An artifact does not match its declared schema (missing column, wrong dtype or shape)."""


class SchemaVersionError(SchemaError):
    """An artifact was written with another schema id or version than this code reads."""


class CorruptChunkError(SchemaError):
    """A stored chunk of an artifact is missing, fails its checksum or does not decode."""


class ArtifactNotFoundError(SuperFlowError, FileNotFoundError):
    """An artifact a reader needs does not exist (its stage has not run, or its write was interrupted)."""


class OutputLockedError(SuperFlowError):
    """Another run holds the lock on the output folder (one writer at a time; `superflow.schemas.lock`)."""
