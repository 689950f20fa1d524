"""Projection heads: pooled 2D teacher features and pooled 3D point features -> unit C-d embeddings.

2D side (paper Sec. 3.3, H_{omega_i}): the paper's head is a 1x1 convolution on the teacher's feature
map, bilinearly upsampled and average-pooled per superpixel. The shards store the pooled teacher
features A_S F, and the head commutes with upsampling and pooling (docs/FEATURES.md, section 2), so
the head here is a Linear(E, C) on those rows: ``K = normalize(W A_S F + b)``.

Departure (docs/FEATURES.md, section 3): we L2-normalise once, *after* pooling and the head; SLidR
normalises every pixel before pooling, which would need the full feature map at every step.

3D side (H_{omega_p}): a Linear(D, C) per point, then ``loss.normalize``
(`superflow.trainer.losses.superpoint_embeddings`, docs/LOSSES.md section 2):

* ``"point_mean"`` (the default; SLidR's and the official SuperFlow's order, the paper's baseline):
  each point's C-d embedding is L2-normalised and averaged per superpoint; the mean is *not*
  normalised again, so a row's norm (< 1 where its points spread) scales its contrastive logits.
* ``"point_mean_renorm"``: as ``point_mean``, then the mean is normalised (unit rows).
* ``"mean_renorm"``: the raw embeddings are averaged per superpoint, then normalised. A mean of
  affine maps is the affine map of the mean, so this mode pools the D-d backbone features first
  and applies the Linear to the M pooled rows instead of the N points: the same value for far
  less work.

The 2D side is unit rows in every mode.
"""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from superflow.trainer.errors import TrainerError
from superflow.trainer.losses import check_normalize_mode, superpoint_embeddings, superpoint_pooling


class ImageHead(nn.Module):
    """Linear(E, C) on pooled teacher features, then L2 normalisation (one row per superpixel).

    Args:
        feature_dim: E, the teacher feature width (shard attribute ``feature_dim``).
        embed_dim: C.
    """

    def __init__(self, feature_dim: int, embed_dim: int) -> None:
        super().__init__()
        self.proj = nn.Linear(feature_dim, embed_dim)

    def forward(self, pooled: Tensor) -> Tensor:
        """(M, E) float pooled teacher features -> (M, C) unit rows (rows of empty superpixels are
        meaningless and must be masked by the caller)."""
        if pooled.dim() != 2 or pooled.shape[1] != self.proj.in_features:
            raise TrainerError(
                f"pooled teacher features must be (M, {self.proj.in_features}); got {tuple(pooled.shape)}. "
                "The shards' feature_dim differs from the one the head was built for."
            )
        # The loss takes dot products at temperature 0.07: keep the embeddings in float32 under AMP.
        return F.normalize(self.proj(pooled.float()).float(), dim=1)


class PointHead(nn.Module):
    """Linear(D, C) on per-point backbone features, pooled per superpoint and L2-normalised per
    ``loss.normalize``.

    Args:
        in_dim: D, the backbone's output width (96 for MinkUNet-18/34).
        embed_dim: C.
        normalize: ``"point_mean"`` (normalise each point, average), ``"point_mean_renorm"``
            (normalise each point, average, normalise the mean) or ``"mean_renorm"`` (average,
            then normalise); see the module docstring.
    """

    def __init__(self, in_dim: int, embed_dim: int, normalize: str = "point_mean") -> None:
        super().__init__()
        check_normalize_mode(normalize)
        self.proj = nn.Linear(in_dim, embed_dim)
        self.normalize = normalize

    def forward(self, point_features: Tensor, superpoint: Tensor, num_superpoints: int) -> tuple[Tensor, Tensor]:
        """Superpoint embeddings Q.

        Args:
            point_features: (N, D) float per-point backbone features.
            superpoint: (N,) int64 batch-global superpoint id, -1 for none.
            num_superpoints: M, the id space (rows of the frame's superpixels).
        Returns:
            ``(q, counts)``: (M, C) rows (zero rows where no point falls; unit rows except under
            ``point_mean``, where a row's norm is that of the mean of its unit point embeddings) and
            (M,) int64 points per superpoint.
        """
        # Pool in float32 whatever the autocast dtype: a superpoint can hold thousands of points.
        if self.normalize != "mean_renorm":
            embeddings = self.proj(point_features.float()).float()
            return superpoint_embeddings(embeddings, superpoint, num_superpoints, normalize=self.normalize)
        pooled, counts = superpoint_pooling(point_features.float(), superpoint, num_superpoints)
        q = self.proj(pooled).float()
        # A superpoint without points would otherwise get the bias as its embedding.
        q = q * (counts > 0).unsqueeze(1).to(q.dtype)
        return F.normalize(q, dim=1), counts


__all__ = ["ImageHead", "PointHead"]
