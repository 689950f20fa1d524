"""DINOv2 ViT definition: official key layout, checkpoint round trip, position-embedding resampling."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tests.pipeline.teachers.teacher_helpers import randomise

from superflow.pipeline.teachers.base import TorchTeacher
from superflow.pipeline.teachers.catalog import build_teacher
from superflow.pipeline.teachers.checkpoints import load_teacher_weights
from superflow.pipeline.teachers.settings import TeacherConfig
from superflow.pipeline.teachers.vit import VIT_CONFIGS, Attention, DinoVisionTransformer, VitConfig

# Written by hand from facebookresearch/dinov2 vision_transformer.py / layers/*.py (hub build: img 518,
# patch 14, LayerScale, MLP FFN, block_chunks=0) and the key list of transformers' convert_dinov2_to_hf.py.
VITS14_TOP_KEYS = {
    "cls_token": (1, 1, 384),
    "pos_embed": (1, 37 * 37 + 1, 384),
    "mask_token": (1, 384),
    "patch_embed.proj.weight": (384, 3, 14, 14),
    "patch_embed.proj.bias": (384,),
    "norm.weight": (384,),
    "norm.bias": (384,),
}
VITS14_BLOCK0_KEYS = {
    "blocks.0.norm1.weight": (384,),
    "blocks.0.norm1.bias": (384,),
    "blocks.0.attn.qkv.weight": (1152, 384),
    "blocks.0.attn.qkv.bias": (1152,),
    "blocks.0.attn.proj.weight": (384, 384),
    "blocks.0.attn.proj.bias": (384,),
    "blocks.0.ls1.gamma": (384,),
    "blocks.0.norm2.weight": (384,),
    "blocks.0.norm2.bias": (384,),
    "blocks.0.mlp.fc1.weight": (1536, 384),
    "blocks.0.mlp.fc1.bias": (1536,),
    "blocks.0.mlp.fc2.weight": (384, 1536),
    "blocks.0.mlp.fc2.bias": (384,),
    "blocks.0.ls2.gamma": (384,),
}


def _meta_shapes(config: VitConfig) -> dict[str, tuple[int, ...]]:
    with torch.device("meta"):
        model = DinoVisionTransformer(config)
    return {key: tuple(value.shape) for key, value in model.state_dict().items()}


def test_vits14_keys_match_the_official_layout() -> None:
    shapes = _meta_shapes(VIT_CONFIGS["dinov2_vits14"])
    expected_block0 = {k: v for k, v in shapes.items() if k.startswith("blocks.0.")}
    assert expected_block0 == VITS14_BLOCK0_KEYS
    assert {k: shapes[k] for k in VITS14_TOP_KEYS} == VITS14_TOP_KEYS
    assert len(shapes) == len(VITS14_TOP_KEYS) + 12 * len(VITS14_BLOCK0_KEYS)


@pytest.mark.parametrize(("name", "dim", "depth"), [("dinov2_vitb14", 768, 12), ("dinov2_vitl14", 1024, 24)])
def test_vitb_and_vitl_use_flat_block_names(name: str, dim: int, depth: int) -> None:
    shapes = _meta_shapes(VIT_CONFIGS[name])
    assert shapes[f"blocks.{depth - 1}.mlp.fc2.weight"] == (dim, 4 * dim)
    assert shapes["pos_embed"] == (1, 1370, dim)
    assert f"blocks.{depth}.norm1.weight" not in shapes
    assert not any(key.startswith("blocks.0.0.") for key in shapes)  # no chunked blocks
    assert len(shapes) == 7 + depth * 14


def test_attention_matches_the_explicit_softmax_formula() -> None:
    attention = randomise(Attention(dim=12, num_heads=3), seed=1)
    x = torch.randn(2, 5, 12, generator=torch.Generator().manual_seed(2))
    qkv = attention.qkv(x).reshape(2, 5, 3, 3, 4).permute(2, 0, 3, 1, 4)
    weights = ((qkv[0] * 4**-0.5) @ qkv[1].transpose(-2, -1)).softmax(-1)
    expected = attention.proj((weights @ qkv[2]).transpose(1, 2).reshape(2, 5, 12))
    torch.testing.assert_close(attention(x), expected, atol=1e-6, rtol=1e-5)


def _keys_cubic_1d(values: np.ndarray, positions: np.ndarray, a: float = -0.75) -> np.ndarray:
    """Independent cubic convolution (Keys, a=-0.75, border-clamped taps), as torch's bicubic uses."""

    def kernel(x: np.ndarray) -> np.ndarray:
        x = np.abs(x)
        near = (a + 2) * x**3 - (a + 3) * x**2 + 1
        far = a * x**3 - 5 * a * x**2 + 8 * a * x - 4 * a
        return np.where(x <= 1, near, np.where(x < 2, far, 0.0))

    base = np.floor(positions)
    out = np.zeros_like(positions)
    for tap in (-1, 0, 1, 2):
        index = np.clip(base + tap, 0, len(values) - 1).astype(int)
        out += kernel(positions - (base + tap)) * values[index]
    return out


def test_pos_embed_resampling_uses_dinov2_scale_factors() -> None:
    config = VitConfig(embed_dim=2, depth=0, num_heads=1)
    model = DinoVisionTransformer(config)
    grid, rows, cols = 37, 16, 32
    row_values = np.random.default_rng(3).normal(size=grid)
    patch = np.zeros((grid, grid, 2))
    patch[:, :, 0] = row_values[:, None]  # varies along rows only
    patch[:, :, 1] = 0.5  # a constant survives resampling exactly
    with torch.no_grad():
        model.pos_embed[0, 0] = torch.tensor([7.0, -7.0])
        model.pos_embed[0, 1:] = torch.from_numpy(patch.reshape(-1, 2)).float()
    with torch.no_grad():
        out = model.interpolate_pos_encoding(rows, cols)[0]
    assert out.shape == (1 + rows * cols, 2)
    torch.testing.assert_close(out[0], torch.tensor([7.0, -7.0]))  # the class token is not resampled
    grid_out = out[1:].reshape(rows, cols, 2).double().numpy()
    # DINOv2 passes scale_factor=(n + 0.1) / 37, and torch samples at (t + 0.5) / scale - 0.5.
    positions = (np.arange(rows) + 0.5) * grid / (rows + 0.1) - 0.5
    np.testing.assert_allclose(grid_out[:, 0, 0], _keys_cubic_1d(row_values, positions), atol=1e-5)
    np.testing.assert_allclose(grid_out[:, :, 1], 0.5, atol=1e-6)
    assert model.interpolate_pos_encoding(grid, grid) is model.pos_embed  # native 518x518 grid


def _small_vits(depth: int = 2) -> DinoVisionTransformer:
    return randomise(DinoVisionTransformer(VitConfig(embed_dim=384, depth=depth, num_heads=6)), seed=4)


def test_vit_round_trip_through_checkpoint_and_224x448_shape(tmp_path: Path) -> None:
    model = _small_vits()
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(model.state_dict(), path)  # the released files are bare state dicts
    reloaded = DinoVisionTransformer(VitConfig(embed_dim=384, depth=2, num_heads=6))
    load_teacher_weights(reloaded, path)
    images = torch.randn(2, 3, 224, 448, generator=torch.Generator().manual_seed(5))
    teacher = TorchTeacher(name="vits-2", module=reloaded, feature_dim=384, stride=14, input_size=(224, 448))
    features = teacher(images)
    assert features.shape == (2, 384, 16, 32)
    with torch.no_grad():
        torch.testing.assert_close(features, model(images), atol=0, rtol=0)


def test_vit_output_is_the_final_norm_patch_tokens() -> None:
    model = _small_vits(depth=1)
    images = torch.randn(1, 3, 28, 42, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        tokens = model.patch_embed(images)
        tokens = torch.cat((model.cls_token, tokens), dim=1) + model.interpolate_pos_encoding(2, 3)
        tokens = model.norm(model.blocks[0](tokens))
        expected = tokens[0, 1:].T.reshape(384, 2, 3)  # token k sits at row k // 3, column k % 3
        torch.testing.assert_close(model(images)[0], expected)


def test_catalog_builds_vits14_from_a_released_layout_file(tmp_path: Path) -> None:
    model = randomise(DinoVisionTransformer(VIT_CONFIGS["dinov2_vits14"]), seed=7)
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(model.state_dict(), path)
    teacher = build_teacher(TeacherConfig(name="dinov2_vits14", checkpoint=str(path), input_size=(28, 56)))
    images = torch.randn(1, 3, 28, 56, generator=torch.Generator().manual_seed(8))
    assert (teacher.name, teacher.feature_dim, teacher.stride) == ("dinov2_vits14", 384, 14)
    with torch.no_grad():
        torch.testing.assert_close(teacher(images), model(images), atol=0, rtol=0)
