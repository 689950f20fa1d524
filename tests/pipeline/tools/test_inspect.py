"""describe_output on a real tiny_world output: the summary's numbers are the output's numbers, the
sample block describes the asked-for sample, and the PNG shows what it says it shows."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from superflow.pipeline.base.errors import MissingRecordError
from superflow.pipeline.tools.inspect import describe_output
from superflow.pipeline.tools.visualize import BOUNDARY_BGR, NO_SUPERPOINT_BGR, id_colours
from superflow.schemas import CAMERA_CHANNELS
from tests.pipeline.run_helpers import baseline_output, copy_output, frames_rows, kept_baseline_output, read_shard


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, tiny_world) -> Path:
    return baseline_output(tmp_path_factory, tiny_world)


def number_after(text: str, label: str) -> float:
    match = re.search(re.escape(label) + r"\s*([0-9.]+)", text)
    assert match is not None, f"{label!r} not in:\n{text}"
    return float(match.group(1))


def pack(bgr: np.ndarray) -> np.ndarray:
    """(P, 3) uint8 colours as (P,) ints, for fast set operations."""
    bgr = np.asarray(bgr, dtype=np.int64)
    return (bgr[:, 0] << 16) | (bgr[:, 1] << 8) | bgr[:, 2]


def test_summary_numbers_match_the_output(baseline: Path) -> None:
    text = describe_output(baseline)
    rows = frames_rows(baseline)
    arrays, attrs = read_shard(baseline / rows[0]["shard"])
    assert "samples: 5 ok, 0 quarantined (of 5)" in text
    assert "shards: 1\nscenes: 1\nsuperpixel backend: slic_fast\nteacher: demo-random-init" in text
    assert "WARNING: the teacher is demo-random-init" in text
    assert f"feature dim: {attrs['feature_dim']}" in text
    assert number_after(text, "per sample (mean): points") == pytest.approx(np.mean([r["num_points"] for r in rows]), abs=0.05)
    assert number_after(text, "superpixels") == pytest.approx(np.mean([r["num_superpixels"] for r in rows]), abs=0.05)
    share = 100 * np.mean(arrays["points/superpoint"] >= 0)
    assert number_after(text, "points with a superpoint:") == pytest.approx(share, abs=0.05)


def test_sample_block_describes_the_asked_sample(baseline: Path) -> None:
    rows = frames_rows(baseline)
    row = rows[2]
    text = describe_output(baseline, sample=row["sample_token"])
    assert f"sample: {row['sample_token']} (shards/shard-00000.zarr index 2)" in text
    assert f"prev {rows[1]['sample_token']}, next {rows[3]['sample_token']}" in text
    arrays, _ = read_shard(baseline / row["shard"])
    p0, p1 = arrays["pairs/offsets"][2:4]
    counts = np.bincount(arrays["pairs/camera"][p0:p1], minlength=6)
    assert "pairs per camera: " + ", ".join(f"{c} {n}" for c, n in zip(CAMERA_CHANNELS, counts)) in text
    m0, m1 = arrays["superpixels/offsets"][2:4]
    assert f"({np.count_nonzero(arrays['superpixels/point_count'][m0:m1])} with points)" in text


def test_unknown_sample_raises(baseline: Path) -> None:
    with pytest.raises(MissingRecordError, match="'nope' is not in"):
        describe_output(baseline, sample="nope")


def test_png_shows_boundaries_and_points_in_their_colours(tmp_path_factory: pytest.TempPathFactory, tiny_world,
                                                          tmp_path: Path) -> None:
    baseline = kept_baseline_output(tmp_path_factory, tiny_world)  # the superpixel maps kept in OUT/work
    token = frames_rows(baseline)[0]["sample_token"]
    text = describe_output(baseline, png_dir=tmp_path)
    png = tmp_path / f"{token}.png"
    assert f"png: {png}" in text
    image = cv2.imread(str(png))
    assert image is not None
    assert np.count_nonzero((image == BOUNDARY_BGR).all(axis=-1)) > 1000
    arrays, _ = read_shard(baseline / frames_rows(baseline)[0]["shard"])
    ids = arrays["points/superpoint"][: arrays["points/offsets"][1]]
    # Every dot colour is one of the sample's superpoint colours (or the no-superpoint grey).
    palette = np.unique(pack(np.vstack([id_colours(np.unique(ids)), [NO_SUPERPOINT_BGR]])))
    present = np.unique(pack(image.reshape(-1, 3)))
    assert np.isin(palette, present).mean() > 0.9


def test_png_without_the_work_folder_still_shows_points(baseline: Path, tmp_path: Path) -> None:
    out = copy_output(baseline, tmp_path / "out")
    shutil.rmtree(out / "work")
    text = describe_output(out, png_dir=tmp_path / "png")
    image = cv2.imread(re.search(r"png: (\S+)", text).group(1))
    assert image is not None
    assert np.count_nonzero((image == BOUNDARY_BGR).all(axis=-1)) < 100  # no superpixel maps, no boundaries


def _onnx_run_config(tmp_path: Path, weights: str | None) -> Path:
    """A config.yaml naming an ONNX superpixel model, with a sidecar of `weights` (None: no sidecar)."""
    from superflow.pipeline.superpixels.onnx_sidecar import Sidecar, sidecar_path

    model = tmp_path / "vfm.onnx"
    model.write_bytes(b"not read by inspect")
    if weights is not None:
        source = {"model_id": "tiny", "weights": weights, "seed": 7}
        sidecar = Sidecar(arch="segformer", vocabulary=("road",), classes=("driveable_surface",), input_size=(8, 8),
                          mean=(0.5, 0.5, 0.5), std=(0.2, 0.2, 0.2), source=source)
        sidecar_path(model).write_text(sidecar.to_json())
    config = tmp_path / "config.yaml"
    config.write_text(f"superpixels:\n  backend: onnx\n  onnx:\n    model_path: {model}\n")
    return config


@pytest.mark.parametrize("weights", ["random-init", "pretrained", None])
def test_a_random_init_superpixel_model_is_flagged(tmp_path: Path, weights: str | None) -> None:
    from superflow.pipeline.tools.inspect import onnx_model_lines

    text = "\n".join(onnx_model_lines(_onnx_run_config(tmp_path, weights)))
    assert f"superpixel model: {tmp_path / 'vfm.onnx'}" in text
    assert ("WARNING: the superpixel model is RANDOM-INIT (seed 7)" in text) == (weights == "random-init")
    assert ("weights pretrained" in text) == (weights == "pretrained")
    assert ("no sidecar" in text) == (weights is None)
