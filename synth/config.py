"""Configuration of the synthetic-world generator (frozen, validated on construction)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from superflow.schemas.errors import ConfigError

_VERSION = re.compile(r"^v1\.0-[A-Za-z0-9_]+$")


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. `keyframes` per scene are 0.5 s apart (a scene lasts about keyframes/2 s);
    `azimuth_steps` LiDAR firings per revolution (1152: 36.9k rays, ~34k returns as in nuScenes sweeps);
    `skip_existing` keeps data files already on disk (tables are always rewritten)."""

    out: Path
    scenes: int = 2
    seed: int = 0
    image_width: int = 640
    image_height: int = 360
    keyframes: int = 40
    version: str = "v1.0-trainval"
    skip_existing: bool = False
    azimuth_steps: int = 1152
    lidar_max_range_m: float = 80.0
    lidar_range_noise_m: float = 0.01
    jpeg_quality: int = 92

    def __post_init__(self) -> None:
        checks = (
            (self.scenes >= 1, f"scenes must be >= 1, got {self.scenes}"),
            (0 <= self.seed < 2**31, f"seed must be in [0, 2**31), got {self.seed}"),
            (16 <= self.image_width <= 4096 and 16 <= self.image_height <= 4096,
             f"image size must be within 16..4096 pixels per side, got {self.image_width}x{self.image_height}"),
            (self.keyframes >= 1, f"keyframes must be >= 1, got {self.keyframes}"),
            (bool(_VERSION.match(self.version)), f"version must look like 'v1.0-trainval', got {self.version!r}"),
            (32 <= self.azimuth_steps <= 8192, f"azimuth_steps must be within 32..8192, got {self.azimuth_steps}"),
            (5.0 <= self.lidar_max_range_m <= 250.0, f"lidar_max_range_m must be within 5..250, got {self.lidar_max_range_m}"),
            (0.0 <= self.lidar_range_noise_m <= 0.2, f"lidar_range_noise_m must be within 0..0.2, got {self.lidar_range_noise_m}"),
            (50 <= self.jpeg_quality <= 100, f"jpeg_quality must be within 50..100, got {self.jpeg_quality}"),
        )
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"synth config: {message}")


def tiny_config(out: Path, *, seed: int = 0) -> SynthConfig:
    """The small world unit tests use: 1 scene of 5 keyframes (~2.5 s), 192x108 images, 2-degree azimuth."""
    return SynthConfig(out=out, scenes=1, seed=seed, image_width=192, image_height=108, keyframes=5, azimuth_steps=180)


def parse_image_size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H); raises ConfigError on anything else."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if match is None:
        raise ConfigError(f"image size must be WIDTHxHEIGHT such as 640x360, got {text!r}")
    return int(match.group(1)), int(match.group(2))
