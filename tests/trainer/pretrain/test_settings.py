"""PretrainConfig: the paper's defaults, the three config layers, and refused combinations."""

from __future__ import annotations

from pathlib import Path
from typing import get_args

import pytest

from superflow.schemas.config import resolve_config, save_resolved_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.losses import NORMALIZE_MODES
from superflow.trainer.settings import Normalize, PretrainConfig


def test_defaults_follow_the_paper() -> None:
    cfg = PretrainConfig()
    m = cfg.model
    assert (m.backbone, m.voxel, m.voxel_size, m.embed_dim) == ("minkunet34", "cubic", 0.1, 64)
    assert cfg.loss.temperature == 0.07
    # The temporal terms are on wherever the data can feed them (semantic superpixels, data.temporal).
    assert cfg.loss.spatial and cfg.loss.d2s and cfg.loss.itl == cfg.loss.ctl == "auto"
    assert cfg.loss.with_temporal(semantic=True, temporal=True)[0].itl is True
    off, why = cfg.loss.with_temporal(semantic=False, temporal=True)
    assert (off.itl, off.ctl) == (False, False) and why is not None and "class-agnostic" in why
    assert cfg.loss.normalize == "point_mean"  # SLidR's order: normalise per point, average, no renormalisation
    loss = cfg.loss
    assert (loss.spatial_weight, loss.d2s_weight, loss.itl_weight, loss.ctl_weight) == (1.0, 1.0, 1.0, 1.0)
    o = cfg.optim
    assert (o.lr, o.weight_decay, o.pct_start) == (0.01, 0.01, 0.2)
    assert (o.div_factor, o.final_div_factor, o.epochs) == (25.0, 100.0, 50)
    assert o.grad_clip_norm == 10.0 and o.amp == "auto"
    assert cfg.data.batch_size == 4 and cfg.run.seed == 0


def test_yaml_then_overrides_and_round_trip(tmp_path: Path) -> None:
    yaml_file = tmp_path / "p.yaml"
    yaml_file.write_text("loss:\n  negatives: sample\noptim:\n  epochs: 3\n")
    overrides = ["optim.epochs=5", "model.voxel=cylindrical", "optim.grad_clip_norm=null"]
    cfg = resolve_config(PretrainConfig, yaml_file, overrides)
    assert cfg.loss.negatives == "sample" and cfg.optim.epochs == 5 and cfg.optim.grad_clip_norm is None
    assert cfg.model.voxel_spec().kind == "cylindrical" and cfg.model.voxel_spec().size == (0.1, 1.0, 0.1)
    saved = save_resolved_config(cfg, tmp_path / "config.yaml")
    assert resolve_config(PretrainConfig, saved) == cfg


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["model.depth=3"], "unknown config key 'model.depth'"),
        (["loss.negatives=global"], "must be one of"),
        (["model.backbone=resnet"], "unknown"),
        (["loss.spatial=false", "loss.d2s=false", "loss.itl=false", "loss.ctl=false"], "every objective is off"),
        (["data.dense=false"], "loss.d2s needs the dense cloud"),
        (["data.temporal=false", "loss.ctl=true"], "set data.temporal=true"),  # auto alone turns itself off
        (["loss.normalize=pixel"], "must be one of point_mean, point_mean_renorm, mean_renorm"),
        (["loss.normalize=point"], "must be one of point_mean, point_mean_renorm, mean_renorm"),  # retired
        (["loss.normalize=pooled"], "must be one of point_mean"),  # retired
        (["run.device=tpu"], "run.device"),
    ],
)
def test_bad_configs_are_refused(overrides: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        resolve_config(PretrainConfig, None, overrides)


def test_slidr_baseline_resolves() -> None:
    cfg = resolve_config(
        PretrainConfig,
        None,
        ["loss.d2s=false", "loss.itl=false", "loss.ctl=false", "data.temporal=false", "data.dense=false"],
    )
    assert cfg.loss.spatial and cfg.loss.uses_image_head and not cfg.data.temporal


def test_normalize_modes_are_the_losses_modes() -> None:
    # The config's Literal and the loss module's list name the same modes in the same order.
    assert get_args(Normalize) == NORMALIZE_MODES
