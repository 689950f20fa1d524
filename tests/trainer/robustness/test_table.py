"""The 8 x 3 table, spec parsing, per-scan seeds, determinism, and rings derived from elevation."""

from __future__ import annotations

import numpy as np
import pytest

from superflow.trainer.robustness.base import CorruptionError
from superflow.trainer.robustness.dataset import derive_rings, rings_of, scan_context
from superflow.trainer.robustness.table import CORRUPTIONS, NAMES, SEVERITIES, corrupt, parse_spec, scan_seed
from tests.trainer.robustness.conftest import context, ring_scan

CHEAP = ("wet_ground", "motion_blur", "beam_missing", "crosstalk", "incomplete_echo", "cross_sensor", "fog")


def test_the_table_has_eight_corruptions_at_three_severities() -> None:
    assert NAMES == ("fog", "wet_ground", "snow", "motion_blur", "beam_missing", "crosstalk", "incomplete_echo",
                     "cross_sensor")
    assert all(len(c.levels) == 3 for c in CORRUPTIONS)
    chosen = {(c.name, s) for c in CORRUPTIONS for s in c.chosen}
    assert chosen == {("motion_blur", "moderate"), ("motion_blur", "heavy"), ("crosstalk", "moderate"), ("crosstalk", "heavy")}


def test_parse_spec() -> None:
    assert len(parse_spec("all")) == 24
    assert parse_spec("snow:heavy,fog") == (("fog", "light"), ("fog", "moderate"), ("fog", "heavy"), ("snow", "heavy"))
    assert parse_spec("beam_missing:1, beam_missing:light") == (("beam_missing", "light"),)
    with pytest.raises(CorruptionError, match="unknown corruption 'rain'"):
        parse_spec("rain")
    with pytest.raises(CorruptionError, match="unknown severity"):
        parse_spec("fog:extreme")


@pytest.mark.parametrize("name", CHEAP)
def test_a_seed_fixes_the_corruption(name: str) -> None:
    points, labels = ring_scan(distance=60.0)
    ctx = context()
    runs = [corrupt(points, labels, name=name, severity="heavy", context=ctx, rng=np.random.default_rng(s))
            for s in (4, 4, 5)]
    np.testing.assert_array_equal(runs[0].points, runs[1].points)
    np.testing.assert_array_equal(runs[0].labels, runs[1].labels)
    if name not in ("wet_ground", "cross_sensor"):  # those two draw nothing
        assert runs[0].points.shape != runs[2].points.shape or not np.array_equal(runs[0].points, runs[2].points)


def test_scan_seeds_differ_by_scan_and_corruption() -> None:
    seeds = {scan_seed(1205, n, s, t) for n in ("fog", "snow") for s in SEVERITIES for t in ("a", "b")}
    assert len(seeds) == 12 and scan_seed(1205, "fog", "light", "a") == scan_seed(1205, "fog", "light", "a")


def test_rings_from_elevation() -> None:
    points, _ = ring_scan()  # ring k at -25 + k degrees: equal bins over the span give back k
    np.testing.assert_array_equal(derive_rings(points[:, :3], 32), points[:, 4].astype(int))
    np.testing.assert_array_equal(rings_of(points[:, :3], np.zeros(len(points), np.uint8), 32), points[:, 4].astype(int))
    stored = np.arange(len(points)) % 7
    np.testing.assert_array_equal(rings_of(points[:, :3], stored, 32), stored)


def test_scan_context_by_class_name() -> None:
    kitti = scan_context(("car", "bicycle", "road", "sidewalk", "pole"), "semantickitti")
    assert kitti.num_rings == 64 and kitti.ground_ids == (3, 4) and kitti.echo_ids == (1, 2)
    assert scan_context(("car",), "nuscenes/v1.0-mini").num_rings == 32
