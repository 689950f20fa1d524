"""One LaserMix step on tiny scans: LaserMix's separate forwards (BatchNorm statistics) and its Lovasz weights."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.batching import IGNORE_TARGET, ScanBatch, collate_scans
from superflow.trainer.downstream.config import SemiConfig, SemiDefaults, SemiSlice
from superflow.trainer.downstream.model import SegmentationModel
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import build_model
from superflow.trainer.semi.mixing import mix_pair
from superflow.trainer.semi.teacher import make_teacher
from superflow.trainer.semi.train import semi_step
from tests.trainer.downstream.helpers import TINY

AREAS = 2
SETTINGS = SemiDefaults(pitch_deg=(-30.0, 10.0), pseudo_threshold=0.5, mt_weight=100.0, lovasz_weight=2.0)


def test_lovasz_weight_by_dataset_as_lasermix_configs_and_overridable() -> None:
    # nuScenes: their Cylinder3D config (Lovasz 2); SemanticKITTI: their MinkUNet-18 config (CE only)
    assert SemiSlice().resolved("nuscenes/v1.0-mini").lovasz_weight == 2.0
    assert SemiSlice().resolved("semantickitti").lovasz_weight == 0.0
    assert SemiSlice().resolved("nuscenes/v1.0-mini") == ((-30.0, 10.0), 0.95, 500.0, 2.0)
    assert SemiSlice().resolved("semantickitti") == ((-25.0, 3.0), 0.9, 200.0, 0.0)
    config = resolve_config(SemiConfig, None, ["semi.lovasz_weight=0.5"])
    assert config.semi.resolved("semantickitti") == ((-25.0, 3.0), 0.9, 200.0, 0.5)
    assert resolve_config(SemiConfig, None, ["semi.lovasz_weight=0"]).semi.resolved("nuscenes").lovasz_weight == 0.0
    explicit = SemiSlice(pitch_deg=(-20.0, 5.0), pseudo_threshold=0.8, mt_weight=1.0, lovasz_weight=3.0)
    assert explicit.resolved("tiny-static") == ((-20.0, 5.0), 0.8, 1.0, 3.0)
    with pytest.raises(ConfigError, match="semi.lovasz_weight"):
        SemiSlice(pitch_deg=(-20.0, 5.0), pseudo_threshold=0.8, mt_weight=1.0).resolved("tiny-static")
    with pytest.raises(ConfigError, match="semi.lovasz_weight"):
        SemiSlice(lovasz_weight=-1.0)


def _batches(scans_dir: Path) -> tuple[ScanBatch, ScanBatch]:
    index = load_scan_index(scans_dir)
    reader = ScanReader(index)
    tokens = [ref.token for ref in index.scans]
    return collate_scans([reader.read(t) for t in tokens[:2]]), collate_scans([reader.read(t) for t in tokens[2:4]])


def _models() -> tuple[SegmentationModel, SegmentationModel]:
    torch.manual_seed(0)
    student, _ = build_model(resolve_config(SemiConfig, None, list(TINY)), "finetune", "random", 3)
    student.train()
    teacher = make_teacher(student)
    with torch.no_grad():  # a teacher whose outputs differ from the student's, as after some EMA steps
        for param in teacher.parameters():
            param.add_(0.05 * torch.randn_like(param))
    teacher.train()
    return student, teacher


def _mixed(sup: ScanBatch, uns: ScanBatch) -> ScanBatch:
    """The 2B LaserMix scans (labels left out: the forward does not see them): mix1 of every pair, then mix2."""
    firsts, seconds = [], []
    for i in range(len(sup.tokens)):
        a, b = (slice(int(x.offsets[i]), int(x.offsets[i + 1])) for x in (sup, uns))
        mix1, mix2 = mix_pair({"xyz": sup.xyz[a], "intensity": sup.intensity[a]},
                              {"xyz": uns.xyz[b], "intensity": uns.intensity[b]}, AREAS, SETTINGS.pitch_deg)
        firsts.append(mix1)
        seconds.append(mix2)
    parts = firsts + seconds
    sizes = torch.tensor([0] + [len(p["xyz"]) for p in parts])
    xyz, intensity = torch.cat([p["xyz"] for p in parts]), torch.cat([p["intensity"] for p in parts])
    return ScanBatch([""] * len(parts), xyz, intensity, torch.zeros(len(xyz), dtype=torch.int64), sizes.cumsum(0))


def _pooled(sup: ScanBatch, uns: ScanBatch) -> ScanBatch:
    offsets = torch.cat([sup.offsets, uns.offsets[1:] + sup.offsets[-1]])
    return ScanBatch(sup.tokens + uns.tokens, torch.cat([sup.xyz, uns.xyz]), torch.cat([sup.intensity, uns.intensity]),
                     torch.cat([sup.label, uns.label]), offsets)


def _bn_buffers(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.state_dict().items() if "running_" in k}


def _run(model: nn.Module, *batches: ScanBatch) -> None:
    with torch.no_grad():
        for batch in batches:
            model(batch.xyz, batch.intensity, batch.offsets)


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.allclose(a[k], b[k], rtol=1e-5, atol=1e-6) for k in a)


@pytest.mark.slow
def test_one_step_runs_lasermix_separate_forwards_in_their_order(scans_dir: Path) -> None:
    sup, uns = _batches(scans_dir)
    student, teacher = _models()
    reference = {name: copy.deepcopy(model) for name, model in (("student", student), ("teacher", teacher))}
    pooled, teacher_reversed = copy.deepcopy(student), copy.deepcopy(teacher)
    semi_step(student, teacher, sup, uns, config=resolve_config(SemiConfig, None, list(TINY)), num_areas=AREAS,
              settings=SETTINGS)
    # LaserMix: student(labelled), student(unlabelled), student(mixed); teacher(unlabelled), teacher(labelled)
    _run(reference["student"], sup, uns, _mixed(sup, uns))
    _run(reference["teacher"], uns, sup)
    assert _same(_bn_buffers(student), _bn_buffers(reference["student"]))
    assert _same(_bn_buffers(teacher), _bn_buffers(reference["teacher"]))
    # the test can fail: one pooled forward of labelled + unlabelled (the former behaviour) gives other statistics,
    # and so does the teacher's other order
    _run(pooled, _pooled(sup, uns), _mixed(sup, uns))
    assert not _same(_bn_buffers(student), _bn_buffers(pooled))
    _run(teacher_reversed, sup, uns)
    assert not _same(_bn_buffers(teacher), _bn_buffers(teacher_reversed))


@pytest.mark.slow
def test_lovasz_weight_zero_is_exactly_the_ce_only_loss(scans_dir: Path) -> None:
    sup, uns = _batches(scans_dir)
    config = resolve_config(SemiConfig, None, list(TINY))
    student, teacher = _models()
    runs = {}
    for weight in (0.0, 2.0):
        s, t = copy.deepcopy(student), copy.deepcopy(teacher)
        runs[weight], _ = semi_step(s, t, sup, uns, config=config, num_areas=AREAS,
                                    settings=SETTINGS._replace(lovasz_weight=weight))
    ce_only, with_lovasz = runs[0.0], runs[2.0]
    assert "sup_lovasz" not in ce_only and "mix_lovasz" not in ce_only  # not computed at weight 0
    assert torch.equal(ce_only["total"], ce_only["sup_ce"] + ce_only["mix_ce"] + 100.0 * ce_only["mt"])
    # the supervised CE is that of the labelled scans' own forward (their own BatchNorm batch statistics)
    alone = copy.deepcopy(student)(sup.xyz, sup.intensity, sup.offsets)
    labelled = sup.targets != IGNORE_TARGET
    assert torch.allclose(ce_only["sup_ce"], F.cross_entropy(alone[labelled], sup.targets[labelled]), rtol=1e-6, atol=0)
    # weight 2: the same CE terms plus twice each Lovasz term
    for key in ("sup_ce", "mix_ce", "mt"):
        assert torch.allclose(with_lovasz[key], ce_only[key], rtol=1e-6, atol=0), key
    expected = (with_lovasz["sup_ce"] + 2.0 * with_lovasz["sup_lovasz"] + with_lovasz["mix_ce"]
                + 2.0 * with_lovasz["mix_lovasz"] + 100.0 * with_lovasz["mt"])
    assert with_lovasz["sup_lovasz"] > 0 and torch.allclose(with_lovasz["total"], expected, rtol=1e-6, atol=0)
