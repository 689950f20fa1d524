"""The config layer: defaults in code, one YAML file, key=value overrides; unknown keys and wrong types fail."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import pytest

from superflow.schemas.config import (
    config_from_dict,
    config_keys,
    config_to_dict,
    resolve_config,
    save_resolved_config,
)
from superflow.schemas.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    n_segments: int = 100
    compactness: float = 10.0
    backend: Literal["slic", "seeds"] = "slic"


@dataclass(frozen=True)
class Outer:
    name: str = "demo"
    limit: Optional[int] = None
    strict: bool = False
    cameras: tuple[str, ...] = ("CAM_FRONT", "CAM_BACK")
    image_size: tuple[int, int] = (224, 448)
    weights: list[float] = field(default_factory=lambda: [1.0, 0.5])
    out: Path = Path("data/out")
    inner: Inner = field(default_factory=Inner)


@dataclass(frozen=True)
class Required:
    dataroot: str
    workers: int = 2


@dataclass(frozen=True)
class Validated:
    workers: int = 2

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cfg.yaml"
    path.write_text(text)
    return path


def test_defaults_come_from_the_dataclasses() -> None:
    assert resolve_config(Outer) == Outer()


def test_yaml_sets_nested_values_and_keeps_other_defaults(tmp_path: Path) -> None:
    path = write(tmp_path, "name: run1\ninner:\n  n_segments: 150\ncameras: [CAM_FRONT]\nimage_size: [10, 20]\n")
    cfg = resolve_config(Outer, path)
    assert cfg.name == "run1"
    assert cfg.inner == Inner(n_segments=150)
    assert cfg.cameras == ("CAM_FRONT",)
    assert cfg.image_size == (10, 20)
    assert cfg.strict is False


def test_empty_yaml_file_means_defaults(tmp_path: Path) -> None:
    assert resolve_config(Outer, write(tmp_path, "")) == Outer()


def test_overrides_are_parsed_by_field_type_and_win_over_yaml(tmp_path: Path) -> None:
    path = write(tmp_path, "limit: 3\ninner:\n  compactness: 2.5\n")
    cfg = resolve_config(
        Outer,
        path,
        [
            "limit=8",
            "strict=true",
            "inner.n_segments=7",
            "inner.backend=seeds",
            "cameras=[CAM_A, CAM_B, CAM_C]",
            "image_size=5,6",
            "weights=[]",
            "out=/tmp/x",
        ],
    )
    assert cfg.limit == 8
    assert cfg.strict is True
    assert cfg.inner == Inner(n_segments=7, compactness=2.5, backend="seeds")
    assert cfg.cameras == ("CAM_A", "CAM_B", "CAM_C")
    assert cfg.image_size == (5, 6)
    assert cfg.weights == []
    assert cfg.out == Path("/tmp/x")


def test_later_override_wins() -> None:
    assert resolve_config(Outer, None, ["limit=1", "limit=2"]).limit == 2


def test_optional_override_accepts_null() -> None:
    assert resolve_config(Outer, None, ["limit=5", "limit=null"]).limit is None
    assert resolve_config(Outer, None, ["limit=None"]).limit is None


@dataclass(frozen=True)
class WithOptionalSection:
    required: Optional[Required] = None


def test_optional_section_is_created_by_setting_its_fields() -> None:
    cfg = resolve_config(WithOptionalSection, None, ["required.dataroot=/d", "required.workers=3"])
    assert cfg.required == Required(dataroot="/d", workers=3)
    assert resolve_config(WithOptionalSection, None, []).required is None
    with pytest.raises(ConfigError, match="required.dataroot"):
        resolve_config(WithOptionalSection, None, ["required.workers=3"])


def test_int_given_to_float_field_is_converted() -> None:
    cfg = config_from_dict(Inner, {"compactness": 3})
    assert cfg.compactness == 3.0 and isinstance(cfg.compactness, float)


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("limt=3", ["'limt'", "limit", "inner"]),
        ("inner.n_segment=3", ["'inner.n_segment'", "n_segments", "compactness"]),
    ],
)
def test_unknown_override_key_names_it_and_lists_valid_keys(override: str, words: list[str]) -> None:
    with pytest.raises(ConfigError) as info:
        resolve_config(Outer, None, [override])
    for word in words:
        assert word in str(info.value)


def test_unknown_yaml_key_names_the_dotted_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"'inner\.colour'.*n_segments, compactness, backend"):
        resolve_config(Outer, write(tmp_path, "inner:\n  colour: red\n"))


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("limit: three\n", "limit"),
        ("strict: 1\n", "strict"),
        ("name: 3\n", "name"),
        ("image_size: [1, 2, 3]\n", "image_size"),
        ("cameras: [1]\n", r"cameras\[0\]"),
        ("inner:\n  n_segments: 1.5\n", r"inner\.n_segments"),
        ("inner:\n  backend: felzenszwalb\n", r"inner\.backend"),
        ("inner: 3\n", "inner"),
    ],
)
def test_wrong_yaml_type_names_the_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        resolve_config(Outer, write(tmp_path, text))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("limit=eight", "expects an int"),
        ("strict=maybe", "expects a bool"),
        ("inner.compactness=soft", "expects a float"),
        ("inner.backend=quick", "must be one of slic, seeds"),
        ("image_size=[1,x]", "expects an int"),
        ("inner=3", "is a section"),
        ("name.first=a", "is a value, not a section"),
        ("limit", "key=value"),
        ("=3", "key=value"),
    ],
)
def test_bad_override_raises_config_error(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        resolve_config(Outer, None, [override])


def test_required_field_without_value_is_an_error() -> None:
    with pytest.raises(ConfigError, match="'dataroot' is required"):
        resolve_config(Required)
    assert resolve_config(Required, None, ["dataroot=/data"]).dataroot == "/data"


def test_post_init_validation_becomes_config_error() -> None:
    with pytest.raises(ConfigError, match="workers must be >= 1"):
        resolve_config(Validated, None, ["workers=0"])


def test_missing_or_invalid_yaml_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        resolve_config(Outer, tmp_path / "absent.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        resolve_config(Outer, write(tmp_path, "a: [1,\n"))
    with pytest.raises(ConfigError, match="mapping"):
        resolve_config(Outer, write(tmp_path, "- 1\n- 2\n"))


@pytest.mark.parametrize("text, message", [
    ("name: a\nlimit: 3\nname: b\n", r"key 'name' appears twice \(lines 1 and 3\); keep one"),
    ("inner:\n  n_segments: 5\n  compactness: 2.0\n  n_segments: 7\n", r"key 'n_segments' appears twice \(lines 2 and 4\)"),
    ("inner:\n  n_segments: 5\ninner:\n  compactness: 2.0\n", r"key 'inner' appears twice \(lines 1 and 3\)"),
])
def test_a_repeated_key_is_refused_naming_the_file_and_both_lines(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"config file {re.escape(str(path))}: {message}"):
        resolve_config(Outer, path)


def test_deeply_nested_yaml_is_one_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nests too deeply|not valid YAML"):
        resolve_config(Outer, write(tmp_path, "a: " + "[" * 100_000 + "]" * 100_000 + "\n"))


def test_config_to_dict_is_plain() -> None:
    assert config_to_dict(Outer()) == {
        "name": "demo",
        "limit": None,
        "strict": False,
        "cameras": ["CAM_FRONT", "CAM_BACK"],
        "image_size": [224, 448],
        "weights": [1.0, 0.5],
        "out": "data/out",
        "inner": {"n_segments": 100, "compactness": 10.0, "backend": "slic"},
    }


def test_saved_config_reads_back_equal(tmp_path: Path) -> None:
    cfg = resolve_config(Outer, None, ["limit=4", "inner.backend=seeds", "cameras=A,B", "out=x/y"])
    path = save_resolved_config(cfg, tmp_path / "sub" / "config.yaml")
    assert path.exists()
    assert not [p for p in path.parent.iterdir() if p.name != "config.yaml"]  # no temporary left behind
    assert resolve_config(Outer, path) == cfg


def test_config_keys_lists_dotted_leaves() -> None:
    assert config_keys(Outer)[-3:] == ("inner.n_segments", "inner.compactness", "inner.backend")


def test_non_dataclass_is_rejected() -> None:
    with pytest.raises(ConfigError, match="dataclass"):
        resolve_config(dict)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Switches:
    itl: bool | Literal["auto"] = "auto"
    mode: int | Literal["all"] = 3
    limit: Optional[int | Literal["all"]] = None


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ([], Switches()),
        (["itl=true", "mode=all", "limit=all"], Switches(itl=True, mode="all", limit="all")),
        (["itl=off", "mode=7", "limit=5"], Switches(itl=False, mode=7, limit=5)),
        (["itl=auto", "limit=null"], Switches()),
    ],
)
def test_union_overrides_take_the_first_member_that_accepts(overrides: list[str], expected: Switches) -> None:
    assert resolve_config(Switches, None, overrides) == expected


def test_union_yaml_values_and_errors_name_every_member(tmp_path: Path) -> None:
    cfg = resolve_config(Switches, write(tmp_path, "itl: false\nmode: all\n"))
    assert cfg == Switches(itl=False, mode="all")
    with pytest.raises(ConfigError, match=r"'itl' expects bool or Literal\['auto'\], got 'maybe'"):
        resolve_config(Switches, None, ["itl=maybe"])
    with pytest.raises(ConfigError, match="'mode' expects int or"):
        resolve_config(Switches, write(tmp_path, "mode: 2.5\n"))
    # The saved config round-trips: a bool stays a bool, the literal a string.
    saved = save_resolved_config(Switches(itl=True, mode="all"), tmp_path / "out.yaml")
    assert resolve_config(Switches, saved) == Switches(itl=True, mode="all")
