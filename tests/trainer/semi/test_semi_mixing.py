"""LaserMix on hand-made scans: every point lands in exactly one output, by its pitch area."""

from __future__ import annotations

import math

import torch

from superflow.trainer.semi.mixing import mix_masks, mix_pair, pitch_areas

PITCH = (-30.0, 10.0)


def _ring(pitches_deg: list[float], start: float) -> torch.Tensor:
    """Points 10 m away at the given pitches; x encodes a unique id so outputs can be traced."""
    rad = torch.tensor(pitches_deg, dtype=torch.float64) * math.pi / 180.0
    r = torch.full_like(rad, 10.0) + start + torch.arange(len(pitches_deg), dtype=torch.float64) * 1e-3
    xyz = torch.stack([r * torch.cos(rad), torch.zeros_like(rad), r * torch.sin(rad)], dim=1)
    return xyz.float()


def test_pitch_areas_follow_linspace_from_up_to_down() -> None:
    # 4 areas of 10 degrees: (0, 10], (-10, 0], (-20, -10], (-30, -20]; outside the range is clamped.
    xyz = _ring([9.0, 1.0, -1.0, -9.0, -11.0, -19.0, -21.0, -29.0, 45.0, -80.0], 0.0)
    assert pitch_areas(xyz, 4, PITCH).tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 0, 3]


def test_mix_takes_even_areas_of_a_and_odd_of_b_and_loses_no_point() -> None:
    torch.manual_seed(0)
    pitches_a = torch.empty(200).uniform_(-35.0, 15.0).tolist()
    pitches_b = torch.empty(150).uniform_(-35.0, 15.0).tolist()
    a = {"xyz": _ring(pitches_a, 0.0), "label": torch.arange(200), "intensity": torch.zeros(200)}
    b = {"xyz": _ring(pitches_b, 100.0), "label": 1000 + torch.arange(150), "intensity": torch.ones(150)}
    for areas in (1, 3, 4, 6):
        area_a, area_b = pitch_areas(a["xyz"], areas, PITCH), pitch_areas(b["xyz"], areas, PITCH)
        mix1, mix2 = mix_pair(a, b, areas, PITCH)
        ids1, ids2 = set(mix1["label"].tolist()), set(mix2["label"].tolist())
        # every point in exactly one output
        assert ids1.isdisjoint(ids2) and ids1 | ids2 == set(range(200)) | set(range(1000, 1150))
        assert len(mix1["label"]) + len(mix2["label"]) == 350
        # by its pitch area: A's even areas and B's odd areas in mix1, the rest in mix2
        assert ids1 == {i for i in range(200) if area_a[i] % 2 == 0} | {1000 + i for i in range(150) if area_b[i] % 2 == 1}
        # the other keys travel with their points
        from_b = mix1["label"] >= 1000
        assert torch.equal(mix1["intensity"], from_b.float())
        assert torch.equal(mix1["xyz"][~from_b], a["xyz"][area_a % 2 == 0])


def test_mix_masks() -> None:
    a1, b1 = mix_masks(torch.tensor([0, 1, 2, 3]), torch.tensor([0, 1, 2, 3]))
    assert a1.tolist() == [True, False, True, False] and b1.tolist() == [False, True, False, True]
