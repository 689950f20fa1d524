"""Known-answer tests for view consistency alignment on the images (pipeline/superpixels/view_consistency.py).

Hand-built overlaps: tiny class maps and point-to-pixel pairs written out by hand, so the rewritten
classes can be checked instance by instance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.base.projection import PixelPairs
from superflow.pipeline.stages.unify import assign_superpoints, superpixel_table
from superflow.pipeline.superpixels.view_consistency import (
    MIN_SHARE,
    MIN_VOTES,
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
    # Points 0 and 3 are in the overlap: camera 0 sees them on the car (8 px), camera 1 on the truck
    # (20 px). Point 1 is seen by camera 0 only, on the car; point 2 by camera 0 only, on the road.
    # The truck has 2 of the car's 3 points: support enough (MIN_VOTES 2, MIN_SHARE 0.25).
    pairs = _pairs((0, 0, 1, 7), (0, 1, 1, 0), (1, 0, 3, 6), (2, 0, 0, 0), (3, 0, 2, 7), (3, 1, 2, 1))
    classes = dominant_instance_classes(4, pairs, results)
    # Camera 0's instances are (road, car): the car becomes a truck; camera 1 is unchanged.
    assert [c.tolist() for c in classes] == [[1, 3], [1, 3]]
    aligned = view_consistent_results(4, pairs, results)
    expected0 = np.ones((H, W), np.int16)
    expected0[:, 6:] = 3
    np.testing.assert_array_equal(aligned[0].class_map, expected0)
    assert aligned[1] is results[1]  # unchanged camera: the same object
    np.testing.assert_array_equal(aligned[0].segments, results[0].segments)
    # All the car's points follow, also point 1 that camera 1 never sees; the road point keeps road.
    table = superpixel_table(aligned, semantic=True, num_classes=NUM_CLASSES)
    assert assign_superpoints(4, pairs, aligned, table).tolist() == [3, 3, 1, 3]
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
    pairs = _pairs((0, 0, 0, 5), (0, 1, 0, 1), (1, 0, 1, 5), (1, 1, 1, 1))
    classes = dominant_instance_classes(2, pairs, [_result(a), _result(b)])
    # Instances are numbered in class order: camera 1 holds (class 1, class 4); its class-4 one becomes 2.
    assert [c.tolist() for c in classes] == [[1, 2], [1, 2]]


def test_a_chain_ends_in_the_largest_instance_class() -> None:
    # Camera 0: a small instance (class 2, 4 px); camera 1: a medium one (class 3, 8 px); camera 2: a
    # large one (class 4, 12 px). Points 0 and 3 are seen by cameras 0 and 1 only, points 1, 2 and 4 by
    # cameras 1 and 2. The medium instance is outvoted by the large one (3 votes to its own 2), so the
    # small one, which follows the medium one's final class, ends in class 4 too.
    cams = [np.ones((H, W), np.int16) for _ in range(3)]
    cams[0][:, 7:] = 2
    cams[1][:, 6:] = 3
    cams[2][:, 5:] = 4
    results = [_result(c) for c in cams]

    def chain(small: int, large: int, shared_with_large: tuple[int, ...]) -> PixelPairs:
        rows = [(0, small, 0, 7), (0, 1, 0, 6), (3, small, 1, 7), (3, 1, 1, 6)]
        for v, point in enumerate(shared_with_large):
            rows += [(point, 1, v, 7), (point, large, v, 7)]
        return _pairs(*rows)

    classes = dominant_instance_classes(5, chain(0, 2, (1, 2, 4)), results)
    assert [c.tolist() for c in classes] == [[1, 4], [1, 4], [1, 4]]
    # The same answer with the cameras listed in the opposite order (the rule does not depend on it).
    rev = [results[2], results[1], results[0]]
    assert [c.tolist() for c in dominant_instance_classes(5, chain(2, 0, (1, 2, 4)), rev)] == [[1, 4], [1, 4], [1, 4]]
    # With two votes each way the medium instance keeps class 3, and the small one follows it.
    tie = chain(0, 2, (1, 2))
    assert [c.tolist() for c in dominant_instance_classes(5, tie, results)] == [[1, 3], [1, 3], [1, 4]]


def test_an_instance_dominated_by_two_takes_the_strongest_dominator_class() -> None:
    # Camera 0: a car instance (class 2, 8 px) that four points see; camera 1 sees two of them on a
    # 12-px class-3 instance, camera 2 the other two on a 20-px class-5 instance: a tie between the
    # other classes, and class 5, backed by the stronger instance, wins.
    c0 = np.ones((H, W), np.int16)
    c0[:, 6:] = 2
    c1 = np.ones((H, W), np.int16)
    c1[:, 5:] = 3
    c2 = np.ones((H, W), np.int16)
    c2[:, 3:] = 5
    pairs = _pairs((0, 0, 0, 6), (0, 1, 0, 7), (2, 0, 1, 6), (2, 1, 1, 7),
                   (1, 0, 0, 7), (1, 2, 0, 7), (3, 0, 1, 7), (3, 2, 1, 7))
    classes = dominant_instance_classes(4, pairs, [_result(c0), _result(c1), _result(c2)])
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


def _edge_car(seen_on_road: int) -> tuple[int, PixelPairs, list]:
    """The case of issue 16: camera 0 holds a 60-px car (class 4; rows 0-5, columns 10-19 of a 12x20
    image) at its right edge with 40 points, the first `seen_on_road` of them also seen by camera 1 on
    its road (class 11, the whole 240-px image, so the larger instance)."""
    cam0 = np.full((12, 20), 11, np.int16)
    cam0[:6, 10:] = 4
    cam1 = np.full((12, 20), 11, np.int16)
    rows = [(p, 0, p // 10, 10 + p % 10) for p in range(40)]
    rows += [(p, 1, 6 + p // 10, p % 10) for p in range(seen_on_road)]
    return 40, _pairs(*rows), [_result(cam0), _result(cam1)]


def test_one_boundary_point_on_a_larger_road_does_not_flip_a_car() -> None:
    n, pairs, results = _edge_car(seen_on_road=1)
    # Camera 0's instances are (car, road); camera 1 has its road only.
    assert [c.tolist() for c in dominant_instance_classes(n, pairs, results)] == [[4, 11], [11]]
    aligned = view_consistent_results(n, pairs, results)
    assert aligned[0] is results[0] and aligned[1] is results[1]
    # Without a support test (the rule before issue 16) the single point turns all 60 car pixels to road.
    old = dominant_instance_classes(n, pairs, results, min_votes=1, min_share=0.0)
    assert [c.tolist() for c in old] == [[11, 11], [11]]


def test_a_car_is_rewritten_once_a_share_of_its_points_supports_the_dominant_class() -> None:
    need = max(MIN_VOTES, math.ceil(MIN_SHARE * 40))
    n, pairs, results = _edge_car(seen_on_road=need - 1)
    assert [c.tolist() for c in dominant_instance_classes(n, pairs, results)] == [[4, 11], [11]]
    n, pairs, results = _edge_car(seen_on_road=need)
    assert [c.tolist() for c in dominant_instance_classes(n, pairs, results)] == [[11, 11], [11]]
    aligned = view_consistent_results(n, pairs, results)
    np.testing.assert_array_equal(aligned[0].class_map, np.full((12, 20), 11, np.int16))
    table = superpixel_table(aligned, semantic=True, num_classes=17)
    assert assign_superpoints(n, pairs, aligned, table).tolist() == [11] * 40
    # The share counts every point of the instance: a larger share asks for more.
    stricter = dominant_instance_classes(n, pairs, results, min_share=(need + 1) / 40)
    assert [c.tolist() for c in stricter] == [[4, 11], [11]]


def test_an_instance_whose_points_are_all_shared() -> None:
    # Camera 0: a car (class 2, 8 px) with 4 points, all seen by camera 1, which holds a larger car
    # (class 2, columns 0-3, 16 px) and a road (class 1, 16 px).
    c0 = np.ones((H, W), np.int16)
    c0[:, 6:] = 2
    c1 = np.ones((H, W), np.int16)
    c1[:, :4] = 2
    results = [_result(c0), _result(c1)]

    def seen(on_road: int) -> PixelPairs:
        rows = []
        for p in range(4):
            rows += [(p, 0, p, 6), (p, 1, p, 5 if p < on_road else 0)]
        return _pairs(*rows)

    assert [c.tolist() for c in dominant_instance_classes(4, seen(2), results)] == [[1, 2], [1, 2]]  # a tie
    assert [c.tolist() for c in dominant_instance_classes(4, seen(3), results)] == [[1, 1], [1, 2]]
    assert [c.tolist() for c in dominant_instance_classes(4, seen(4), results)] == [[1, 1], [1, 2]]


def test_a_single_point_never_flips_an_instance_even_its_only_point() -> None:
    # Camera 0: a car (class 2, 8 px) that one point sees, also seen by camera 1 on a 20-px truck.
    results = _two_cameras()
    pairs = _pairs((0, 0, 1, 7), (0, 1, 1, 0))
    assert [c.tolist() for c in dominant_instance_classes(1, pairs, results)] == [[1, 2], [1, 3]]
    # Two points of two, both on the truck: rewritten.
    pairs = _pairs((0, 0, 1, 7), (0, 1, 1, 0), (1, 0, 2, 7), (1, 1, 2, 0))
    assert [c.tolist() for c in dominant_instance_classes(2, pairs, results)] == [[1, 3], [1, 3]]


def test_no_pairs_and_bad_support_settings() -> None:
    results = _two_cameras()
    empty = PixelPairs(np.zeros(0, np.int32), np.zeros(0, np.uint8), np.zeros((0, 2), np.float32), 0)
    assert [c.tolist() for c in dominant_instance_classes(3, empty, results)] == [[1, 2], [1, 3]]
    for votes, share in ((0, 0.25), (2, -0.1), (2, 1.5)):
        with pytest.raises(StageError, match="min_votes"):
            dominant_instance_classes(3, empty, results, min_votes=votes, min_share=share)
