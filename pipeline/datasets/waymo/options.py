"""`dataset.waymo.*`: which returns and which LiDARs become points (the Waymo adapter's only settings)."""

from __future__ import annotations

from dataclasses import dataclass

from superflow.schemas.errors import ConfigError

LIDAR_NAMES = ("TOP", "FRONT", "SIDE_LEFT", "SIDE_RIGHT", "REAR")


@dataclass(frozen=True)
class WaymoOptions:
    """The Waymo adapter's settings (`dataset.waymo.*`).

    Attributes:
        returns: the range-image returns turned into points, 1 (strongest), 2 (second) or both; a
            frame's points are TOP's returns in this order, then each further LiDAR's.
        lidars: the LiDARs read, TOP first: TOP alone (the only one with labels and per-pixel poses), or
            with any of FRONT, SIDE_LEFT, SIDE_RIGHT, REAR (their points carry label 0).
    """

    returns: tuple[int, ...] = (1, 2)
    lidars: tuple[str, ...] = ("TOP",)

    def __post_init__(self) -> None:
        returns, lidars = tuple(self.returns), tuple(self.lidars)
        if not returns or any(r not in (1, 2) for r in returns) or len(set(returns)) != len(returns):
            raise ConfigError(f"dataset.waymo.returns must be [1], [2] or [1, 2], got {list(returns)}")
        unknown = [name for name in lidars if name not in LIDAR_NAMES]
        if unknown or not lidars or lidars[0] != "TOP" or len(set(lidars)) != len(lidars):
            raise ConfigError(f"dataset.waymo.lidars must start with TOP and name distinct LiDARs of "
                              f"{list(LIDAR_NAMES)}, got {list(lidars)}")
