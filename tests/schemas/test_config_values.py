"""Every float config key must be finite (NaN, +-inf refused at read time) unless its field opts out;
the saved config.yaml has the permissions of the other outputs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from superflow.schemas.config import ALLOW_NONFINITE, config_from_dict, resolve_config
from superflow.schemas.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class Inner:
    scale: float = 1.0
    limit: float | None = None
    size: tuple[float, float] = (1.0, 2.0)
    ceiling: float = dataclasses.field(default=float("inf"), metadata={ALLOW_NONFINITE: True})


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = Inner()
    weights: dict[str, float] = dataclasses.field(default_factory=dict)


@pytest.mark.parametrize("override, key", [
    ("inner.scale=nan", "inner.scale"),
    ("inner.scale=inf", "inner.scale"),
    ("inner.scale=-inf", "inner.scale"),
    ("inner.limit=nan", "inner.limit"),
    ("inner.size=[1.0,nan]", "inner.size[1]"),
])
def test_nonfinite_overrides_are_refused_naming_the_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"config key '{__import__('re').escape(key)}' must be a finite number"):
        resolve_config(Outer, None, [override])


def test_nonfinite_yaml_values_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("inner:\n  scale: .nan\n")
    with pytest.raises(ConfigError, match="'inner.scale' must be a finite number, got nan"):
        resolve_config(Outer, path)
    with pytest.raises(ConfigError, match=r"'weights.a' must be a finite number"):
        config_from_dict(Outer, {"weights": {"a": float("inf")}})


def test_finite_values_and_declared_exceptions_pass() -> None:
    cfg = resolve_config(Outer, None, ["inner.scale=2.5", "inner.limit=null", "inner.ceiling=inf"])
    assert cfg.inner.scale == 2.5 and cfg.inner.limit is None and cfg.inner.ceiling == float("inf")


def test_saved_config_has_the_permissions_of_other_outputs(tmp_path: Path) -> None:
    import os

    from superflow.schemas.config import save_resolved_config

    other = tmp_path / "frames.parquet"
    other.write_bytes(b"x")  # any file written the ordinary way
    saved = save_resolved_config(Outer(), tmp_path / "config.yaml")
    assert os.stat(saved).st_mode & 0o777 == os.stat(other).st_mode & 0o777
    assert resolve_config(Outer, saved) == Outer()
