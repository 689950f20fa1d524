"""Similarity maps: the arrays drawn are the cosine similarities of the stored / computed features."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from superflow.schemas import CAMERA_CHANNELS
from superflow.trainer.cli import main
from superflow.trainer.errors import TrainerError
from superflow.trainer.similarity import similarity_figure
from superflow.trainer.similarity.maps import cosine_to, default_query, similarity_maps
from superflow.trainer.similarity.render import TITLE_BAND_PX, draw_similarity
from superflow.trainer.similarity.sample import backbone_point_features, read_shard_sample
from tests.trainer.data.data_fixtures import Fixture


def _direct_cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))


def test_cosine_to_is_the_textbook_formula() -> None:
    f = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.0], [1.0, 1.0]])
    assert cosine_to(f, np.array([2.0, 0.0])).tolist() == pytest.approx([1.0, 0.0, -1.0, 2 ** -0.5])


def _hand_made() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "point_features": rng.standard_normal((6, 4)),
        "superpoint": np.array([0, 1, -1, 2, 1, 0]),
        "pooled": rng.standard_normal((3, 5)),
        # points 0, 1, 2, 4 seen by camera 2; 3 and 5 by camera 0; point 1 by both
        "pair_point": np.array([1, 0, 2, 4, 3, 5, 1]),
        "pair_camera": np.array([2, 2, 2, 2, 0, 0, 0]),
        "pair_uv": np.array([[10, 5], [20, 6], [30, 7], [40, 8], [50, 9], [60, 10], [70, 11]], np.float32),
        "image_size": np.tile(np.array([[100, 50]]), (6, 1)),
    }


def test_maps_are_cosine_similarities_in_the_query_camera() -> None:
    d = _hand_made()
    maps = similarity_maps(**d, query=1)
    assert maps.camera == 2 and maps.image_size == (100, 50)  # the query's first pair
    assert maps.point_index.tolist() == [1, 0, 2, 4] and maps.query_uv.tolist() == [10, 5]
    for k, p in enumerate(maps.point_index):
        assert maps.sim3d[k] == pytest.approx(_direct_cosine(d["point_features"][p], d["point_features"][1]))
        s = d["superpoint"][p]
        if s < 0:
            assert np.isnan(maps.sim2d[k])
        else:
            assert maps.sim2d[k] == pytest.approx(_direct_cosine(d["pooled"][s], d["pooled"][1]))
    assert maps.sim3d[0] == pytest.approx(1.0) and maps.sim2d[0] == pytest.approx(1.0)


def test_query_must_be_projected_and_in_a_superpixel() -> None:
    d = _hand_made()
    with pytest.raises(TrainerError, match="no superpixel"):
        similarity_maps(**d, query=2)
    d["pair_point"] = np.where(d["pair_point"] == 4, 1, d["pair_point"])
    with pytest.raises(TrainerError, match="projects into no camera"):
        similarity_maps(**d, query=4)
    with pytest.raises(TrainerError, match="outside"):
        similarity_maps(**d, query=6)


def test_default_query_is_nearest_the_centre_of_the_first_camera() -> None:
    d = _hand_made()
    d["pair_uv"][4] = [49, 26]  # point 3 in camera 0, near (50, 25)
    assert default_query(d["superpoint"], d["pair_point"], d["pair_camera"], d["pair_uv"], d["image_size"]) == 3


def test_figure_from_shards_and_a_backbone(shards: tuple[Fixture, Path], tmp_path: Path) -> None:
    fixture, backbone = shards
    token = sorted(fixture.samples)[0]
    truth = fixture.samples[token]
    sample = read_shard_sample(fixture.root, token)
    assert np.array_equal(sample.xyz, truth.xyz) and np.array_equal(sample.superpoint, truth.superpoint)
    assert np.array_equal(sample.pooled, truth.pooled.astype(np.float32))
    query = int(next(p for p in sample.pair_point if sample.superpoint[p] >= 0))
    maps, png = similarity_figure(backbone, fixture.root, token, tmp_path / "sim.png", point=query)
    features = backbone_point_features(backbone, sample.xyz, sample.intensity)
    assert features.shape[0] == len(truth.xyz)
    for k, p in enumerate(maps.point_index):
        assert maps.sim3d[k] == pytest.approx(_direct_cosine(features[p], features[query]), abs=1e-5)
        s = truth.superpoint[p]
        expected = np.nan if s < 0 else _direct_cosine(truth.pooled[s].astype(np.float64),
                                                     truth.pooled[truth.superpoint[query]].astype(np.float64))
        assert maps.sim2d[k] == pytest.approx(expected, abs=1e-6, nan_ok=True)
    import cv2

    picture = cv2.imread(str(png))
    assert picture.shape[1] == 2 * 64 and picture.shape[0] == 64 + 2 * TITLE_BAND_PX  # header + two titled panels
    assert sample.cameras == tuple(CAMERA_CHANNELS)
    # The header names the camera: another channel name changes the header and nothing else.
    other = cv2.imread(str(draw_similarity(maps, tmp_path / "other.png", teacher=sample.teacher, camera="CAM_OTHER",
                                           token=token)))
    again = cv2.imread(str(draw_similarity(maps, tmp_path / "again.png", teacher=sample.teacher,
                                           camera=sample.cameras[maps.camera], token=token)))
    assert np.array_equal(again, picture)
    assert not np.array_equal(other[:TITLE_BAND_PX], picture[:TITLE_BAND_PX])
    assert np.array_equal(other[TITLE_BAND_PX:], picture[TITLE_BAND_PX:])
    with pytest.raises(TrainerError, match="image extension"):  # nothing OpenCV writes: refused, nothing written
        draw_similarity(maps, tmp_path / "sim.figure", teacher=sample.teacher)
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_file()) == ["again.png", "other.png", "sim.png"]


def test_cli_similarity(shards: tuple[Fixture, Path], tmp_path: Path) -> None:
    fixture, backbone = shards
    token = sorted(fixture.samples)[0]
    result = CliRunner().invoke(main, ["similarity", "--model", str(backbone), "--data",
                                       str(fixture.root), "--sample", token, "--out", str(tmp_path / "s.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "s.png").is_file() and "similarity of point" in result.output
    bad = CliRunner().invoke(main, ["similarity", "--model", str(backbone), "--data",
                                    str(fixture.root), "--sample", "nope", "--out", str(tmp_path / "t.png")])
    assert bad.exit_code != 0 and "not an ok sample" in bad.output


def test_colours_stretch_over_the_panel_range_and_grey_out_nan() -> None:
    from superflow.trainer.similarity.render import similarity_colors

    rgb = similarity_colors(np.array([0.9, 0.95, 1.0, np.nan]))
    assert rgb[0, 2] > 100 and rgb[0, 0] < 50  # the least similar is blue (JET low end)
    assert rgb[2, 0] > 100 and rgb[2, 2] < 50  # the most similar is red
    assert rgb[3].tolist() == [128, 128, 128]
