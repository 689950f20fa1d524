"""`dataset.cameras`: empty means the dataset's own cameras in its order (recorded in config.yaml), an
explicit list is taken in its order, and a repeated or unknown camera is refused before any work."""

from __future__ import annotations

from pathlib import Path

import pytest
from tests.pipeline.run_helpers import baseline_output, frames_rows, read_shard, run_sync, tiny_config

from superflow.pipeline.run.preprocess import open_run_dataset
from superflow.schemas import CAMERA_CHANNELS
from superflow.schemas.config import resolve_config
from superflow.pipeline.run.settings import PipelineConfig
from superflow.schemas.errors import ConfigError


def test_empty_cameras_are_the_dataset_s_in_its_order(tiny_world, tmp_path_factory: pytest.TempPathFactory) -> None:
    config, dataset = open_run_dataset(tiny_config(tiny_world))
    assert config.dataset.cameras == CAMERA_CHANNELS and dataset.dataset.cameras == CAMERA_CHANNELS
    assert dataset.adapter() is dataset.adapter()  # opened once, kept by the resolved input side
    reordered = tuple(reversed(CAMERA_CHANNELS))
    kept, _ = open_run_dataset(tiny_config(tiny_world, f"dataset.cameras=[{','.join(reordered)}]"))
    assert kept.dataset.cameras == reordered
    out = baseline_output(tmp_path_factory, tiny_world)
    assert resolve_config(PipelineConfig, out / "config.yaml").dataset.cameras == CAMERA_CHANNELS
    _, attrs = read_shard(out / frames_rows(out)[0]["shard"])
    assert attrs["camera_channels"] == list(CAMERA_CHANNELS)


@pytest.mark.parametrize(("cameras", "message"), [
    ("[CAM_FRONT,CAM_FRONT]", r"must name distinct cameras of the dataset \['CAM_FRONT', 'CAM_FRONT_RIGHT'"),
    ("[CAM_FRONT,FRONT_LEFT]", r"got \['CAM_FRONT', 'FRONT_LEFT'\]"),
])
def test_a_repeated_or_unknown_camera_is_refused_before_any_work(tiny_world, tmp_path: Path, cameras: str,
                                                                 message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        run_sync(tiny_world, tmp_path / "out", f"dataset.cameras={cameras}")
    assert not (tmp_path / "out").exists()
