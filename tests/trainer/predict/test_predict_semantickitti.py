"""`predict --format semantickitti`: one .label per velodyne scan, raw ids that round-trip through learning_map.

Synthetic SemanticKITTI (sequences 00 and 08) -> the pipeline's scans folder -> a tiny linear probe on
00 -> predictions of 08. Each file must hold one uint32 per point of its velodyne .bin; mapped back
through the pipeline's own ``learning_map`` the raw ids must be the model's classes point for point, and
scored against the sequence's labels/*.label the way the semantic-kitti-api does (``& 0xFFFF``, then
learning_map, class 0 ignored) they must give `evaluate`'s mIoU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from superflow.pipeline.datasets.semantickitti.constants import CLASS_NAMES as PIPELINE_NAMES
from superflow.pipeline.datasets.semantickitti.constants import LEARNING_MAP, LEARNING_MAP_INV as PIPELINE_INV
from superflow.pipeline.run.scans import write_scans
from superflow.synth.kitti import write_synthetic_kitti
from superflow.trainer.cli import main
from superflow.trainer.downstream.checkpoint import load_segmentation
from superflow.trainer.downstream.evaluate import evaluate_model, predict_scan
from superflow.trainer.downstream.scans import ScanReader, load_scan_index
from superflow.trainer.downstream.train import train_downstream
from superflow.trainer.eval.metrics import SegmentationMeter
from superflow.trainer.predict.semantickitti import CLASS_NAMES, LEARNING_MAP_INV, raw_labels
from tests.trainer.downstream.helpers import NO_AUGMENT, tiny_config

pytestmark = pytest.mark.slow  # synthetic KITTI, its scans and a tiny probe: ~30 s


class Kitti:
    def __init__(self, root: Path) -> None:
        self.dataroot = write_synthetic_kitti(root / "kitti", sequences=("00", "08"), scans_per_sequence=3,
                                              azimuth_steps=180).root
        self.scans = write_scans("semantickitti", self.dataroot, root / "scans").out
        config = tiny_config("optim.epochs=20", "run.cache_features=true", "data.val_scenes=[08]", *NO_AUGMENT)
        self.model = train_downstream(config, self.scans, root / "lp", mode="linear_probe", init="random").model_path


@pytest.fixture(scope="module")
def kitti(tmp_path_factory: pytest.TempPathFactory) -> Kitti:
    return Kitti(tmp_path_factory.mktemp("predict_kitti"))


def _predict(kitti: Kitti, out: Path, *extra: str) -> None:
    result = CliRunner().invoke(main, ["predict", "--data", str(kitti.scans), "--model", str(kitti.model), "--format",
                                       "semantickitti", "--out", str(out), "--device", "cpu", "--no-progress", *extra])
    assert result.exit_code == 0, result.output


def test_the_trainers_tables_are_semantickittis() -> None:
    assert LEARNING_MAP_INV == dict(PIPELINE_INV) and CLASS_NAMES == tuple(PIPELINE_NAMES)
    learned = np.arange(20)
    assert [LEARNING_MAP[int(r)] for r in raw_labels(learned)] == learned.tolist()


def test_files_match_the_scans_and_round_trip_through_learning_map(kitti: Kitti, tmp_path: Path) -> None:
    out = tmp_path / "pred"
    _predict(kitti, out, "--dataroot", str(kitti.dataroot), "--scenes", "08")
    files = sorted((out / "sequences").rglob("*.label"))
    velodyne = sorted((kitti.dataroot / "sequences" / "08" / "velodyne").glob("*.bin"))
    assert [p.relative_to(out).as_posix() for p in files] == [f"sequences/08/predictions/{v.stem}.label" for v in velodyne]
    model, _ = load_segmentation(kitti.model)
    index = load_scan_index(kitti.scans)
    reader = ScanReader(index)
    meter = SegmentationMeter(len(CLASS_NAMES) + 1, ignore_index=0)
    for label_file, bin_file in zip(files, velodyne):
        assert label_file.stat().st_size == 4 * (bin_file.stat().st_size // 16)  # one uint32 per point
        raw = np.fromfile(label_file, dtype="<u4")
        assert set(np.unique(raw).tolist()) <= set(LEARNING_MAP_INV.values()) - {0}
        learned = np.array([LEARNING_MAP[int(r)] for r in raw & 0xFFFF])
        scan = reader.read(f"08_{bin_file.stem}")
        np.testing.assert_array_equal(learned, predict_scan(model, scan, torch.device("cpu")).argmax(axis=1) + 1)
        truth = np.fromfile(kitti.dataroot / "sequences" / "08" / "labels" / label_file.name, dtype="<u4") & 0xFFFF
        meter.update(learned, np.array([LEARNING_MAP[int(t)] for t in truth]))
    scores = evaluate_model(kitti.model, kitti.scans, val_scenes=["08"], voting=False, device="cpu", write=False)
    assert meter.miou() == pytest.approx(scores.miou, abs=1e-12) and scores.num_scans == len(files)


def test_without_a_dataroot_the_same_bytes_are_written(kitti: Kitti, tmp_path: Path) -> None:
    _predict(kitti, tmp_path / "a", "--dataroot", str(kitti.dataroot))
    _predict(kitti, tmp_path / "b")
    a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*.label"))
    assert len(a) == 6 and a == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*.label"))
    assert all((tmp_path / "a" / p).read_bytes() == (tmp_path / "b" / p).read_bytes() for p in a)


@pytest.mark.parametrize(("extra", "message"), [
    (("--split", "val"), "--split names nuScenes"),
    (("--meta", "use_lidar=true"), "--meta fills nuScenes"),
    (("--format", "nuscenes-lidarseg", "--split", "val"), "nuscenes-lidarseg writes nuScenes results"),
    (("--scenes", "99"), "not scenes of"),
])
def test_what_does_not_fit_is_refused(kitti: Kitti, tmp_path: Path, extra: tuple[str, ...], message: str) -> None:
    args = ["predict", "--data", str(kitti.scans), "--model", str(kitti.model), "--out", str(tmp_path / "r")]
    if "--format" not in extra:
        args += ["--format", "semantickitti"]
    result = CliRunner().invoke(main, [*args, *extra])
    assert result.exit_code != 0 and message in result.output
    assert not (tmp_path / "r").exists()
