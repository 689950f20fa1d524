"""Cosine-similarity maps of 3D backbone features and 2D teacher features (`superflow-train similarity`).

* `maps`: the pure computation (`similarity_maps`), the arrays the figure is drawn from;
* `sample`: one sample of a shard folder, and an exported backbone's per-point features on it;
* `render`: the two-panel PNG;
* `similarity_figure`: all three, for the command.
"""

from __future__ import annotations

import os
from pathlib import Path

from superflow.trainer.similarity.maps import SimilarityMaps, default_query, similarity_maps
from superflow.trainer.similarity.render import draw_similarity, load_camera_image
from superflow.trainer.similarity.sample import backbone_point_features, read_shard_sample

__all__ = ["similarity_figure"]


def similarity_figure(backbone: str | os.PathLike[str], data_dir: str | os.PathLike[str], token: str,
                      out: str | os.PathLike[str], *, point: int | None = None,
                      image: str | os.PathLike[str] | None = None) -> tuple[SimilarityMaps, Path]:
    """Compute the maps of sample ``token`` for query ``point`` (None: `default_query`) and draw them to ``out``."""
    sample = read_shard_sample(data_dir, token)
    features = backbone_point_features(backbone, sample.xyz, sample.intensity)
    query = point if point is not None else default_query(sample.superpoint, sample.pair_point, sample.pair_camera,
                                                          sample.pair_uv, sample.image_size)
    maps = similarity_maps(features, sample.superpoint, sample.pooled, sample.pair_point, sample.pair_camera,
                           sample.pair_uv, sample.image_size, query)
    picture = load_camera_image(image, maps.image_size) if image is not None else None
    channel = sample.cameras[maps.camera] if maps.camera < len(sample.cameras) else f"camera {maps.camera}"
    return maps, draw_similarity(maps, out, teacher=sample.teacher, image=picture, camera=channel, token=token)
