"""`BackboneConfig`: the backbone and voxel keys pretraining and the downstream commands share."""

from __future__ import annotations

import pytest

from superflow.schemas.config import resolve_config
from superflow.schemas.errors import ConfigError
from superflow.trainer.downstream.config import DownstreamConfig
from superflow.trainer.settings import PretrainConfig


@pytest.mark.parametrize("config", [PretrainConfig, DownstreamConfig])
@pytest.mark.parametrize(("override", "message"), [
    ("model.backbone=minkunet7", "model.backbone 'minkunet7' is unknown"),
    ("model.voxel_size=0", "model.voxel_size and model.voxel_phi_deg must be > 0"),
    ("model.voxel_phi_deg=-1", "model.voxel_size and model.voxel_phi_deg must be > 0"),
    ("model.width_scale=5", "model.width_scale must lie in (0, 4]"),
])
def test_both_commands_refuse_a_bad_backbone_alike(config: type, override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("]", r"\]")):
        resolve_config(config, None, [override])


@pytest.mark.parametrize("config", [PretrainConfig, DownstreamConfig])
def test_both_commands_build_the_same_voxel_grid(config: type) -> None:
    cubic = resolve_config(config, None, ["model.voxel_size=0.2"]).model.voxel_spec()
    assert (cubic.kind, cubic.size) == ("cubic", (0.2, 0.2, 0.2))
    cylinder = resolve_config(config, None, ["model.voxel=cylindrical", "model.voxel_phi_deg=2"]).model.voxel_spec()
    assert (cylinder.kind, cylinder.size) == ("cylindrical", (0.1, 2.0, 0.1))


def test_each_command_keeps_its_own_keys() -> None:
    with pytest.raises(ConfigError, match="embed_dim"):
        resolve_config(PretrainConfig, None, ["model.embed_dim=0"])
    with pytest.raises(ConfigError, match="bn_momentum"):
        resolve_config(DownstreamConfig, None, ["model.bn_momentum=2"])
    with pytest.raises(ConfigError):  # fine-tuning's BatchNorm momentum is no pretraining key
        resolve_config(PretrainConfig, None, ["model.bn_momentum=0.1"])
