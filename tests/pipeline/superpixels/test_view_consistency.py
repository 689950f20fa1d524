"""Known-answer tests for view consistency alignment on the images (pipeline/superpixels/view_consistency.py).

Hand-built overlaps: tiny class maps and point-to-pixel pairs written out by hand, so the rewritten
classes can be checked instance by instance.
"""

from __future__ import annotations

import numpy as np
import pytest

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.projection import PixelPairs
from superflow.pipeline.stages.unify import assign_superpoints, superpixel_table
from superflow.pipeline.superpixels.view_consistency import (
    dominant_instance_classes,
    view_consistent_results,
    with_instance_classes,
)
from superflow.pipeline.superpixels.result import result_from_labels

H, W = 4, 8
NUM_CLASSES = 6


def _pairs(*rows: tuple[int, int, int, int]) -> PixelPairs:
    """(point, camera, row v, column u) tuples -> pairs at those pixels' centres."""
    arr = np.array(rows, dtype=np.int64).reshape(-1, 4)
    uv = np.stack([arr[:, 3] + 0.5, arr[:, 2] + 0.5], axis=1).astype(np.float32)
    return PixelPairs(arr[:, 0].astype(np.int32), arr[:, 1].astype(np.uint8), uv, int(arr[:, 0].max(initial=-1)) + 1)


def _result(class_map: np.ndarray):
    """A semantic result whose instances are the columns blocks given by distinct classes."""
    cm = np.asarray(class_map, np.int16)
    return result_from_labels(cm.astype(np.int32), cm)


def _two_cameras():
    # Camera 0 (front): columns 0-5 road (class 1, 24 px), columns 6-7 a car (class 2, 8 px) at its
    # right edge. Camera 1 (front-right): the same car's other half, but labelled truck (class 3) over
    # columns 0-4 (20 px), then road (class 1) over columns 5-7 (12 px).
    cam0 = np.ones((H, W), np.int16)
    cam0[:, 6:] = 2
    cam1 = np.ones((H, W), np.int16)
    cam1[:, :5] = 3
    return [_result(cam0), _result(cam1)]


def test_the_minority_instance_takes_the_dominant_class_on_all_its_pixels() -> None:
    results = _two_cameras()
    # Point 0 is in the overlap: camera 0 sees it on the car (8 px), camera 1 on the truck (20 px).
    # Point 1 is seen by camera 0 only, on the car; point 2 by camera 0 only, on the road.
    pairs = _pairs((0, 0, 1, 7), (0, 1, 1, 0), (1, 0, 3, 6), (2, 0, 0, 0))
    classes = dominant_instance_classes(3, pairs, results)
    # Camera 0's instances are (road, car): the car becomes a truck; camera 1 is unchanged.
    assert [c.tolist() for c in classes] == [[1, 3], [1, 3]]
    aligned = view_consistent_results(3, pairs, results)
    expected0 = np.ones((H, W), np.int16)
    expected0[:, 6:] = 3
    np.testing.assert_array_equal(aligned[0].class_map, expected0)
    assert aligned[1] is results[1]  # unchanged camera: the same object
    np.testing.assert_array_equal(aligned[0].segments, results[0].segments)
    # All the car's points follow, also point 1 that camera 1 never sees; the road point keeps road.
    table = superpixel_table(aligned, semantic=True, num_classes=NUM_CLASSES)
    assert assign_superpoints(3, pairs, aligned, table).tolist() == [3, 3, 1]
    # The table's pixel counts are those of the rewritten maps: no car (class 2) pixel is left.
    assert table.pixel_count.tolist() == [0, 24 + 12, 0, 8 + 20, 0, 0]


def test_without_a_shared_point_nothing_changes() -> None:
    results = _two_cameras()
    pairs = _pairs((0, 0, 1, 7), (1, 1, 1, 0))  # the car and the truck are seen by one camera each
    assert [c.tolist() for c in dominant_instance_classes(2, pairs, results)] == [[1, 2], [1, 3]]
    aligned = view_consistent_results(2, pairs, results)
    assert aligned[0] is results[0] and aligned[1] is results[1]


def test_equal_areas_go_to_the_first_camera() -> None:
    a = np.ones((H, W), np.int16)
    a[:, 4:] = 2  # class 2 over 16 px
    b = np.ones((H, W), np.int16)
    b[:, :4] = 4  # class 4 over 16 px
    pairs = _pairs((0, 0, 0, 5), (0, 1, 0, 1))
    classes = dominant_instance_classes(1, pairs, [_result(a), _result(b)])
    # Instances are numbered in class order: camera 1 holds (class 1, class 4); its class-4 one becomes 2.
    assert [c.tolist() for c in classes] == [[1, 2], [1, 2]]


def test_a_chain_ends_in_the_largest_instance_class() -> None:
    # Camera 0: a small instance (class 2, 4 px); camera 1: a medium one (class 3, 8 px); camera 2: a
    # large one (class 4, 12 px). Point 0 is seen by cameras 0 and 1 only, points 1 and 2 by cameras 1
    # and 2. The medium instance is outvoted by the large one (2 votes to 1), so the small one, which
    # follows the medium one's final class, ends in class 4 too.
    cams = [np.ones((H, W), np.int16) for _ in range(3)]
    cams[0][:, 7:] = 2
    cams[1][:, 6:] = 3
    cams[2][:, 5:] = 4
    results = [_result(c) for c in cams]
    pairs = _pairs((0, 0, 0, 7), (0, 1, 0, 6), (1, 1, 0, 7), (1, 2, 0, 7), (2, 1, 1, 7), (2, 2, 1, 7))
    classes = dominant_instance_classes(3, pairs, results)
    assert [c.tolist() for c in classes] == [[1, 4], [1, 4], [1, 4]]
    # The same answer with the cameras listed in the opposite order (the rule does not depend on it).
    rev = [results[2], results[1], results[0]]
    pairs_rev = _pairs((0, 2, 0, 7), (0, 1, 0, 6), (1, 1, 0, 7), (1, 0, 0, 7), (2, 1, 1, 7), (2, 0, 1, 7))
    assert [c.tolist() for c in dominant_instance_classes(3, pairs_rev, rev)] == [[1, 4], [1, 4], [1, 4]]
    # With one vote each way the medium instance keeps class 3, and the small one follows it.
    tie = _pairs((0, 0, 0, 7), (0, 1, 0, 6), (1, 1, 0, 7), (1, 2, 0, 7))
    assert [c.tolist() for c in dominant_instance_classes(2, tie, results)] == [[1, 3], [1, 3], [1, 4]]


def test_an_instance_dominated_by_two_takes_the_strongest_dominator_class() -> None:
    # Camera 0: a car instance (class 2, 8 px) that two points see; camera 1 sees one of them on a
    # 12-px class-3 instance, camera 2 the other on a 20-px class-5 instance: class 5 wins.
    c0 = np.ones((H, W), np.int16)
    c0[:, 6:] = 2
    c1 = np.ones((H, W), np.int16)
    c1[:, 5:] = 3
    c2 = np.ones((H, W), np.int16)
    c2[:, 3:] = 5
    pairs = _pairs((0, 0, 0, 6), (0, 1, 0, 7), (1, 0, 0, 7), (1, 2, 0, 7))
    classes = dominant_instance_classes(2, pairs, [_result(c0), _result(c1), _result(c2)])
    assert [c.tolist() for c in classes] == [[1, 5], [1, 3], [1, 5]]


def test_class_agnostic_results_are_refused() -> None:
    results = [result_from_labels(np.zeros((H, W), np.int32))]
    with pytest.raises(StageError, match="semantic"):
        dominant_instance_classes(1, _pairs((0, 0, 0, 0)), results)
    with pytest.raises(StageError, match="instances"):
        with_instance_classes(_two_cameras(), [np.zeros(3, np.int16), np.zeros(2, np.int16)])


def test_a_few_boundary_points_do_not_flip_an_instance_whose_overlap_agrees() -> None:
    # Camera 0: a car (class 2, columns 6-7, 8 px). Camera 1: a larger car (class 2, columns 0-3,
    # 16 px) beside a road (class 1, 16 px). Two shared points land on the car in both views, one
    # boundary point lands on camera 1's road: the car keeps its class (2 votes car, 1 road).
    c0 = np.ones((H, W), np.int16)
    c0[:, 6:] = 2
    c1 = np.ones((H, W), np.int16)
    c1[:, :4] = 2
    pairs = _pairs((0, 0, 0, 6), (0, 1, 0, 0), (1, 0, 1, 6), (1, 1, 1, 1), (2, 0, 2, 7), (2, 1, 2, 5))
    results = [_result(c0), _result(c1)]
    assert [c.tolist() for c in dominant_instance_classes(3, pairs, results)] == [[1, 2], [1, 2]]
    # One car vote against one road vote: a tie keeps the instance's own class.
    tie = _pairs((0, 0, 0, 6), (0, 1, 0, 0), (2, 0, 2, 7), (2, 1, 2, 5))
    assert [c.tolist() for c in dominant_instance_classes(3, tie, results)] == [[1, 2], [1, 2]]
    # Two road votes against one car vote: the whole car becomes road.
    outvoted = _pairs((0, 0, 0, 6), (0, 1, 0, 0), (1, 0, 1, 6), (1, 1, 1, 5), (2, 0, 2, 7), (2, 1, 2, 6))
    assert [c.tolist() for c in dominant_instance_classes(3, outvoted, results)] == [[1, 1], [1, 2]]
