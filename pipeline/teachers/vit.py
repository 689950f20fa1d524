"""DINOv2 ViT-S/14, ViT-B/14 and ViT-L/14 as frozen teachers, in the official checkpoint key layout.

The module tree mirrors facebookresearch/dinov2 `models/vision_transformer.py` as the torch-hub models
build it (img_size 518, patch 14, LayerScale init 1.0, MLP FFN, `block_chunks=0`, no register tokens,
`interpolate_offset=0.1`, no antialias), so `dinov2_vit{s,b,l}14_pretrain.pth` loads with strict key
matching: cls_token, pos_embed (1, 37*37+1, E), mask_token, patch_embed.proj.{weight,bias},
blocks.N.{norm1, attn.qkv, attn.proj, ls1.gamma, norm2, mlp.fc1, mlp.fc2, ls2.gamma}, norm.{weight,bias}.
The released files have flat `blocks.N` (no chunked `blocks.0.N`), for ViT-L too.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from superflow.pipeline.base.errors import FeatureError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class VitConfig:
    """Architecture of one DINOv2 ViT; the defaults are those of the released /14 models."""

    embed_dim: int
    depth: int
    num_heads: int
    mlp_ratio: float = 4.0
    patch_size: int = 14
    pos_grid: int = 37  # 518 / 14: the token grid the position embeddings were trained at
    # DINO's historical kludge; changes the resampled values, keep it. 0 resamples to the grid size
    # itself, as transformers' Dinov2Model does (see interpolate_pos_encoding).
    interpolate_offset: float = 0.1
    layerscale_init: float = 1.0
    layer_norm_eps: float = 1e-6


VIT_CONFIGS: dict[str, VitConfig] = {
    "dinov2_vits14": VitConfig(embed_dim=384, depth=12, num_heads=6),
    "dinov2_vitb14": VitConfig(embed_dim=768, depth=12, num_heads=12),
    "dinov2_vitl14": VitConfig(embed_dim=1024, depth=24, num_heads=16),
}


class PatchEmbed(nn.Module):
    """(B, 3, H, W) -> (B, H/p * W/p, E) by a stride-p convolution (key: patch_embed.proj)."""

    def __init__(self, patch_size: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    """Multi-head self-attention with a fused qkv projection (keys: attn.qkv, attn.proj)."""

    def __init__(self, dim: int, num_heads: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=True)
        self.proj = nn.Linear(dim, dim, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        batch, tokens, dim = x.shape
        qkv = self.qkv(x).reshape(batch, tokens, 3, self.num_heads, dim // self.num_heads).permute(2, 0, 3, 1, 4)
        # Same maths as DINOv2's explicit softmax(q k^T / sqrt(d)) v, with the fused kernel's memory use.
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])
        return self.proj(out.transpose(1, 2).reshape(batch, tokens, dim))


class LayerScale(nn.Module):
    """Per-channel scale of a residual branch (key: gamma)."""

    def __init__(self, dim: int, init_value: float) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init_value))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Mlp(nn.Module):
    """fc1 -> GELU (exact) -> fc2 (keys: mlp.fc1, mlp.fc2)."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block: x + ls1(attn(norm1 x)), then x + ls2(mlp(norm2 x))."""

    def __init__(self, config: VitConfig) -> None:
        super().__init__()
        dim = config.embed_dim
        self.norm1 = nn.LayerNorm(dim, eps=config.layer_norm_eps)
        self.attn = Attention(dim, config.num_heads)
        self.ls1 = LayerScale(dim, config.layerscale_init)
        self.norm2 = nn.LayerNorm(dim, eps=config.layer_norm_eps)
        self.mlp = Mlp(dim, int(dim * config.mlp_ratio))
        self.ls2 = LayerScale(dim, config.layerscale_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class DinoVisionTransformer(nn.Module):
    """DINOv2 backbone returning the final-norm patch tokens as a map: (B, 3, H, W) -> (B, E, H/14, W/14).

    The class token takes part in attention but is not returned. Weights start at zero / torch defaults:
    this definition is meant to be filled from a checkpoint, never used with random weights.
    """

    def __init__(self, config: VitConfig) -> None:
        super().__init__()
        self.config = config
        dim = config.embed_dim
        self.patch_embed = PatchEmbed(config.patch_size, dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, config.pos_grid**2 + 1, dim))
        self.mask_token = nn.Parameter(torch.zeros(1, dim))  # used only by DINOv2 training; kept for the keys
        self.blocks = nn.ModuleList(Block(config) for _ in range(config.depth))
        self.norm = nn.LayerNorm(dim, eps=config.layer_norm_eps)

    def interpolate_pos_encoding(self, rows: int, cols: int) -> torch.Tensor:
        """Position embeddings for a (rows, cols) token grid: (1, 1 + rows*cols, E).

        Bicubic resampling of the 37x37 grid with DINOv2's scale factors ((n + 0.1) / 37), which torch
        uses for the sampling positions, so the values match the hub models, not only the shape. With
        `interpolate_offset=0` the grid is resampled to (rows, cols) directly (sampling step 37 / n), which
        is what transformers' Dinov2Model does: the same weights then give its features exactly.
        """
        grid = self.config.pos_grid
        if rows == grid and cols == grid:
            return self.pos_embed
        pos = self.pos_embed.float()
        patch_pos = pos[:, 1:].reshape(1, grid, grid, -1).permute(0, 3, 1, 2)
        offset = self.config.interpolate_offset
        if offset:
            scale = ((rows + offset) / grid, (cols + offset) / grid)
            patch_pos = F.interpolate(patch_pos, scale_factor=scale, mode="bicubic", align_corners=False)
        else:
            patch_pos = F.interpolate(patch_pos, size=(rows, cols), mode="bicubic", align_corners=False)
        if tuple(patch_pos.shape[-2:]) != (rows, cols):
            raise FeatureError(f"position-embedding resampling gave {tuple(patch_pos.shape[-2:])}, not {(rows, cols)}")
        patch_pos = patch_pos.permute(0, 2, 3, 1).reshape(1, rows * cols, -1)
        return torch.cat((pos[:, :1], patch_pos), dim=1).to(self.pos_embed.dtype)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        patch = self.config.patch_size
        # Python ints: under ONNX tracing the shape would be a tensor, and the resampled position
        # embeddings are a constant of the (fixed) input size anyway.
        height, width = int(images.shape[-2]), int(images.shape[-1])
        if height % patch or width % patch:
            raise FeatureError(f"ViT input {height}x{width} is not a multiple of the patch size {patch}")
        rows, cols = height // patch, width // patch
        tokens = self.patch_embed(images)
        tokens = torch.cat((self.cls_token.expand(tokens.shape[0], -1, -1), tokens), dim=1)
        tokens = tokens + self.interpolate_pos_encoding(rows, cols)
        for block in self.blocks:
            tokens = block(tokens)
        patch_tokens = self.norm(tokens)[:, 1:]
        return patch_tokens.transpose(1, 2).reshape(tokens.shape[0], -1, rows, cols)

