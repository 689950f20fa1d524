"""The SuperFlow++ pretraining objectives, one function per term of the paper, and their weighted sum.

Each function reads `StepEmbeddings` (rows as ``loss.normalize`` made them, see `model.py`) and calls
the loss primitives of `superflow.trainer.losses`. The contrastive terms take the rows as they are
(``normalize=False``: under ``point_mean`` a superpoint's norm scales its logits, as in SLidR); the
dense-to-sparse term normalises both rows itself, so Eq. 4 is a cosine distance in every mode
(docs/LOSSES.md, section 2). Masking rules:

* a row takes part in a 2D-3D term when its superpoint has a point and its superpixel a pixel;
* temporal terms use only rows valid at both times, and skip every row of a sample whose neighbour
  at t - dt / t + dt is a fallback (the sample standing in for a missing neighbour at a scene end);
* ``loss.temporal_neighbours`` picks the neighbours: ``both`` (t - dt and t + dt, the paper's three
  frames), ``prev`` (t - dt only) or ``next`` (t + dt only, the paper's two-frame rows). Every
  objective then reads only those frames: the spatial term averages over t and the neighbours used,
  ITL and CTL over the directions used;
* the row-to-row correspondence across time comes from semantic superpixels (the same batch-global id
  names the same class of the same sample at every time step), so the frames must share one id space.

Negatives follow ``loss.negatives`` (`_negative_kwargs`). With ``"gathered"`` every term calls an
all-gather, and every rank makes the same calls in the same order whatever its data (a term with no
valid row still takes part), or the collectives would hang.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from superflow.trainer.errors import TrainerError
from superflow.trainer.losses import (
    cross_sensor_temporal_loss,
    dense_to_sparse_loss,
    spatial_loss,
    temporal_loss,
)
from superflow.trainer.pretrain.model import FrameEmbeddings, StepEmbeddings
from superflow.trainer.settings import LossConfig

TERMS = ("spatial", "d2s", "itl", "ctl")


@dataclass(eq=False)
class LossTerms:
    """The step's loss terms (None where switched off) and their weighted sum."""

    total: Tensor
    spatial: Tensor | None = None
    d2s: Tensor | None = None
    itl: Tensor | None = None
    ctl: Tensor | None = None

    def values(self) -> dict[str, float]:
        """Plain floats for logging: every switched-on term and ``total``."""
        out = {name: float(getattr(self, name).detach()) for name in TERMS if getattr(self, name) is not None}
        out["total"] = float(self.total.detach())
        return out


def _negative_kwargs(config: LossConfig, sample_index: Tensor) -> dict[str, Any]:
    if config.negatives == "sample":
        return {"sample_index": sample_index}
    return {"gather_negatives": config.negatives == "gathered"}


def spatial_objective(emb: StepEmbeddings, config: LossConfig) -> Tensor:
    """Spatial contrastive loss, Eq. 5: L_sc(Q^f, K^f) averaged over the frames f in {t, t - dt, t + dt}
    present in the step and picked by ``loss.temporal_neighbours`` (`used_frames`).

    A fallback neighbour frame is a real LiDAR-camera pair (the sample itself), so it counts here.
    """
    frames = used_frames(emb, config)
    qs, ks, valids = [f.q for f in frames], [_image(f) for f in frames], [f.valid for f in frames]
    if config.negatives == "sample":
        return spatial_loss(
            qs, ks, valids, config.temperature, sample_indices=[f.sample_index for f in frames], normalize=False
        )
    gather = config.negatives == "gathered"
    return spatial_loss(qs, ks, valids, config.temperature, gather_negatives=gather, normalize=False)


def dense_to_sparse_objective(emb: StepEmbeddings, config: LossConfig) -> Tensor:
    """Dense-to-sparse consistency, Eq. 4: mean of 1 - <q^d_i, q^t_i> over superpoints with points in
    both the dense cloud (keyframe + sweeps, pooled with the dense superpoints) and the keyframe."""
    if emb.dense_q is None or emb.dense_point_count is None:
        raise TrainerError("the dense-to-sparse loss needs the dense cloud; set data.dense=true or loss.d2s=false")
    current = emb.current
    valid = (emb.dense_point_count > 0) & (current.point_count > 0)
    # A cosine under every loss.normalize mode (a no-op on rows that are unit already).
    return dense_to_sparse_loss(emb.dense_q, current.q, valid, normalize=True)


def intra_temporal_objective(emb: StepEmbeddings, fallback: tuple[Tensor, Tensor], config: LossConfig) -> Tensor:
    """Intra-sensor temporal contrastive loss, Eq. 6: mean of L_tc(Q^t, Q^{t+dt}) and L_tc(Q^t, Q^{t-dt})
    (only the direction ``loss.temporal_neighbours`` names when it is ``next`` or ``prev``).

    Args:
        emb: the step's embeddings (needs prev and next).
        fallback: ((B,) bool prev_is_fallback, (B,) bool next_is_fallback).
        config: temperature and negatives.
    """
    current = emb.current

    def term(other: FrameEmbeddings, is_fallback: Tensor) -> tuple[Tensor, Tensor]:
        valid = _temporal_valid(current, other, is_fallback)
        kwargs = _negative_kwargs(config, current.sample_index)
        return temporal_loss(current.q, other.q, valid, config.temperature, normalize=False, **kwargs), valid

    return _mean_of_directions([term(other, fallback[d]) for other, d in _neighbours(emb, config, "loss.itl")])


def cross_temporal_objective(emb: StepEmbeddings, fallback: tuple[Tensor, Tensor], config: LossConfig) -> Tensor:
    """Cross-sensor temporal contrastive loss, Eq. 7: mean of L_cc(Q^t, K^{t+dt}) and L_cc(Q^t, K^{t-dt})
    (only the direction ``loss.temporal_neighbours`` names when it is ``next`` or ``prev``).

    Args: as in `intra_temporal_objective`.
    """
    current = emb.current

    def term(other: FrameEmbeddings, is_fallback: Tensor) -> tuple[Tensor, Tensor]:
        valid = _temporal_valid(current, other, is_fallback)
        kwargs = _negative_kwargs(config, current.sample_index)
        loss = cross_sensor_temporal_loss(
            current.q, _image(other), valid, config.temperature, normalize=False, **kwargs
        )
        return loss, valid

    return _mean_of_directions([term(other, fallback[d]) for other, d in _neighbours(emb, config, "loss.ctl")])


def pretrain_objectives(emb: StepEmbeddings, fallback: tuple[Tensor, Tensor], config: LossConfig) -> LossTerms:
    """Every switched-on term and the weighted total ``sum_term weight_term * L_term``.

    Raises:
        TrainerError: loss.itl or loss.ctl still ``"auto"`` (the loop resolves them against the data
            first: `superflow.trainer.pretrain.build.resolve_for_data`).
    """
    if "auto" in (config.itl, config.ctl):
        raise TrainerError("loss.itl/loss.ctl are still 'auto'; resolve them against the data first "
                           "(superflow.trainer.pretrain.build.resolve_for_data)")
    terms: dict[str, Tensor] = {}
    if config.spatial:
        terms["spatial"] = spatial_objective(emb, config)
    if config.d2s:
        terms["d2s"] = dense_to_sparse_objective(emb, config)
    if config.itl:
        terms["itl"] = intra_temporal_objective(emb, fallback, config)
    if config.ctl:
        terms["ctl"] = cross_temporal_objective(emb, fallback, config)
    weights = {
        "spatial": config.spatial_weight,
        "d2s": config.d2s_weight,
        "itl": config.itl_weight,
        "ctl": config.ctl_weight,
    }
    total = torch.stack([weights[name] * value for name, value in terms.items()]).sum()
    return LossTerms(total=total, **terms)


def _image(frame: FrameEmbeddings) -> Tensor:
    if frame.k is None:
        raise TrainerError("the 2D embeddings were not computed; build PretrainModel with use_image=True")
    return frame.k


def used_frames(emb: StepEmbeddings, config: LossConfig) -> list[FrameEmbeddings]:
    """The frames the objectives read, t first: t, then t - dt and t + dt where present and picked by
    ``loss.temporal_neighbours``."""
    picked = {"both": ("prev", "next"), "prev": ("prev",), "next": ("next",)}[config.temporal_neighbours]
    others = [getattr(emb, name) for name in ("prev", "next") if name in picked]
    return [emb.current, *(f for f in others if f is not None)]


def _neighbours(emb: StepEmbeddings, config: LossConfig, switch: str) -> list[tuple[FrameEmbeddings, int]]:
    """(frame, index into the step's (prev, next) fallback flags) of each neighbour used: t + dt first."""
    which = config.temporal_neighbours
    picked = [(emb.next, 1, "t + dt")] if which in ("both", "next") else []
    picked += [(emb.prev, 0, "t - dt")] if which in ("both", "prev") else []
    missing = [label for other, _, label in picked if other is None]
    if missing:
        raise TrainerError(
            f"{switch} needs the frame(s) at {' and '.join(missing)} (loss.temporal_neighbours={which}); "
            f"set data.temporal=true or {switch}=false"
        )
    for other, _, _ in picked:
        if not torch.equal(other.superpixel_offsets, emb.current.superpixel_offsets):
            raise TrainerError(
                f"{switch} needs one superpixel id space shared by t - dt, t and t + dt (semantic superpixels), "
                "but the frames' superpixel counts differ. Preprocess with a semantic superpixel backend, "
                f"or set {switch}=false."
            )
    return [(other, index) for other, index, _ in picked]


def _temporal_valid(current: FrameEmbeddings, other: FrameEmbeddings, is_fallback: Tensor) -> Tensor:
    """Rows valid at both times whose sample has a real neighbour."""
    real = ~is_fallback.to(torch.bool)[current.sample_index]
    return current.valid & other.valid & real


def _mean_of_directions(terms: list[tuple[Tensor, Tensor]]) -> Tensor:
    """Mean over the directions used (+dt, -dt) that have a valid row.

    Why: at a scene end one direction is all fallback and its term is a graph-attached 0; averaging it
    in would halve the other direction's weight for that batch.
    """
    used = [loss for loss, valid in terms if bool(valid.any())]
    if not used:
        return terms[0][0] * 0.0
    return torch.stack(used).mean()


__all__ = [
    "TERMS",
    "LossTerms",
    "cross_temporal_objective",
    "dense_to_sparse_objective",
    "intra_temporal_objective",
    "pretrain_objectives",
    "spatial_objective",
    "used_frames",
]
