"""Pretraining losses of SuperFlow++ (paper Sec. 3.3 and Sec. 4), one function per equation.

Conventions shared by every loss here:

* Superpoint / superpixel embeddings are ``(M, C)`` float, row ``i`` of ``q`` and row ``i`` of ``k``
  describe the same superpixel id (a positive pair); every other valid row is a negative.
* ``valid`` ``(M,)`` bool drops rows whose superpixel has no point or no pixel (a count of 0 on
  either side). A dropped row is neither an anchor nor a negative, so it cannot change the value.
* ``normalize=True`` (the default of the loss functions) L2-normalises q and k before the dot
  product, so the loss sees cosine similarities; the pretraining objectives pass ``normalize=False``
  to the contrastive terms and feed them the embeddings exactly as ``loss.normalize`` made them
  (`superpoint_embeddings`; under ``point_mean`` a superpoint's row is shorter than 1).
* Negatives: by default every valid row of the local batch (what the peers do). ``sample_index``
  (M,) int64 restricts an anchor's negatives to rows of its own sample (so the same class in another
  sample is no false negative). ``gather_negatives=True`` instead appends the keys of every
  `torch.distributed` rank (gradient only through the local keys); it is a no-op when no process
  group is initialised.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor

from superflow.schemas.errors import ConfigError
from superflow.trainer.errors import TrainerError

logger = logging.getLogger(__name__)

DEFAULT_TEMPERATURE = 0.07


def superpoint_pooling(point_features: Tensor, superpoint_ids: Tensor, num_superpoints: int) -> tuple[Tensor, Tensor]:
    """Average point (or pixel) features per superpoint (superpixel): the grouping before Eq. 2.

    Args:
        point_features: (N, C) float.
        superpoint_ids: (N,) int64 in ``[-1, num_superpoints)``; -1 marks a point in no superpixel.
            int64 is required so batch offsets never wrap (the peers' uint8 ids wrapped at batch 15).
        num_superpoints: M, the size of the id space of the whole batch.
    Returns:
        ``(pooled, counts)``: (M, C) mean feature (zeros where empty) and (M,) int64 member counts.
    """
    if point_features.dim() != 2 or not point_features.is_floating_point():
        raise TrainerError(f"point_features must be (N, C) float; got {tuple(point_features.shape)}")
    if superpoint_ids.dtype != torch.int64 or superpoint_ids.shape != point_features.shape[:1]:
        raise TrainerError(
            f"superpoint_ids must be ({point_features.shape[0]},) int64; got {tuple(superpoint_ids.shape)} "
            f"{superpoint_ids.dtype}. Cast ids to int64 before offsetting them per sample."
        )
    if superpoint_ids.numel() and (int(superpoint_ids.min()) < -1 or int(superpoint_ids.max()) >= num_superpoints):
        raise TrainerError(
            f"superpoint ids must lie in [-1, {num_superpoints}); got [{int(superpoint_ids.min())}, "
            f"{int(superpoint_ids.max())}]. Compact sparse ids with compact_ids first."
        )
    member = superpoint_ids >= 0
    ids = superpoint_ids[member]
    sums = point_features.new_zeros((num_superpoints, point_features.shape[1]))
    sums = sums.index_add(0, ids, point_features[member])
    counts = torch.bincount(ids, minlength=num_superpoints)
    return sums / counts.clamp(min=1).unsqueeze(1).to(sums.dtype), counts


NORMALIZE_MODES = ("point_mean", "point_mean_renorm", "mean_renorm")
# Names used before the modes were named for what they do; refused with the new name in the message.
RETIRED_NORMALIZE = {"point": "point_mean_renorm", "pooled": "mean_renorm"}


def check_normalize_mode(normalize: str) -> None:
    """Refuse anything but a `NORMALIZE_MODES` name; a retired name is told what it is called now.

    Raises:
        TrainerError: naming the mode and the valid ones.
    """
    if normalize in NORMALIZE_MODES:
        return
    hint = ""
    if normalize in RETIRED_NORMALIZE:
        hint = (f"; {normalize!r} is the retired name of {RETIRED_NORMALIZE[normalize]!r} "
                "(SLidR's order, no renormalisation, is 'point_mean'; docs/LOSSES.md section 2)")
    raise TrainerError(f"loss.normalize must be one of {', '.join(NORMALIZE_MODES)}, got {normalize!r}{hint}")


def superpoint_embeddings(
    point_embeddings: Tensor, superpoint_ids: Tensor, num_superpoints: int, *, normalize: str = "point_mean"
) -> tuple[Tensor, Tensor]:
    """Superpoint embeddings Q from C-d point embeddings, normalised where ``loss.normalize`` says.

    * ``"point_mean"`` (SLidR's and the official SuperFlow's order): every point's embedding is
      L2-normalised and the superpoint takes their mean, **not** normalised again. A row's norm is
      1 only when all its points point the same way, less the more they spread; the contrastive
      logits <q, k> / tau are then |q| cos / tau (an effective temperature tau / |q| per row).
    * ``"point_mean_renorm"``: as ``point_mean``, then the mean is L2-normalised (unit rows, cosine
      logits; each point still weighs alike in its superpoint's direction).
    * ``"mean_renorm"``: the raw embeddings are averaged, then the mean is L2-normalised (unit rows;
      longer point embeddings weigh more).

    Args:
        point_embeddings: (N, C) float point embeddings (after the point head).
        superpoint_ids: (N,) int64 in ``[-1, num_superpoints)``, as in `superpoint_pooling`.
        num_superpoints: M.
        normalize: one of `NORMALIZE_MODES`.
    Returns:
        ``(q, counts)``: (M, C) rows (zero rows where no point falls; unit rows except under
        ``point_mean``) and (M,) int64 counts.
    """
    check_normalize_mode(normalize)
    if normalize != "mean_renorm":
        point_embeddings = F.normalize(point_embeddings, dim=1)
    pooled, counts = superpoint_pooling(point_embeddings, superpoint_ids, num_superpoints)
    if normalize == "point_mean":
        return pooled, counts
    return F.normalize(pooled, dim=1), counts


def batch_superpoint_ids(local_ids: Tensor, sample_index: Tensor, ids_per_sample: int) -> Tensor:
    """Give every sample its own id range: ``local + sample * ids_per_sample`` in int64 (-1 stays -1).

    Args:
        local_ids: (N,) integer ids in ``[-1, ids_per_sample)`` within their sample.
        sample_index: (N,) integer sample of each row.
        ids_per_sample: size of one sample's id space (e.g. 6 cameras x 150 SLIC segments, or 17).
    Returns:
        (N,) int64 batch-wide ids.
    """
    local = local_ids.long()
    if local.numel() and (int(local.min()) < -1 or int(local.max()) >= ids_per_sample):
        raise TrainerError(f"local superpixel ids must lie in [-1, {ids_per_sample})")
    shifted = local + sample_index.long() * ids_per_sample
    return torch.where(local >= 0, shifted, torch.full_like(shifted, -1))


def compact_ids(ids: Tensor) -> tuple[Tensor, Tensor]:
    """Renumber sparse non-negative int64 ids (any size, e.g. beyond 2**31) to ``0..M-1``.

    Args:
        ids: (N,) int64, -1 for none.
    Returns:
        ``(compact, unique)``: (N,) int64 in ``[-1, M)`` and (M,) int64 original id of each new id.
    """
    if ids.dtype != torch.int64:
        raise TrainerError(f"ids must be int64, got {ids.dtype}")
    member = ids >= 0
    unique, inverse = torch.unique(ids[member], return_inverse=True)
    compact = torch.full_like(ids, -1)
    compact[member] = inverse
    return compact, unique


def valid_pairs(*counts: Tensor) -> Tensor:
    """(M,) bool: rows whose count is positive in every given (M,) count vector."""
    if not counts:
        raise TrainerError("valid_pairs needs at least one count vector")
    valid = counts[0] > 0
    for c in counts[1:]:
        valid = valid & (c > 0)
    return valid


def _check_pair(q: Tensor, k: Tensor, valid: Tensor) -> None:
    if q.dim() != 2 or q.shape != k.shape:
        raise TrainerError(f"q and k must both be (M, C); got {tuple(q.shape)} and {tuple(k.shape)}")
    if valid.dtype != torch.bool or valid.shape != q.shape[:1]:
        raise TrainerError(f"valid must be ({q.shape[0]},) bool; got {tuple(valid.shape)} {valid.dtype}")


def _gather_keys(k: Tensor) -> tuple[Tensor, int]:
    """All ranks' keys concatenated, the local block keeping its gradient; returns (keys, local start).

    Every rank must call this (even with 0 rows) or the collectives hang.
    """
    world, rank = dist.get_world_size(), dist.get_rank()
    size = torch.tensor([k.shape[0]], device=k.device)
    sizes = [torch.zeros_like(size) for _ in range(world)]
    dist.all_gather(sizes, size)
    counts = [int(s.item()) for s in sizes]
    padded = k.new_zeros((max(counts), k.shape[1]))
    padded[: k.shape[0]] = k.detach()
    blocks = [torch.zeros_like(padded) for _ in range(world)]
    dist.all_gather(blocks, padded)
    # all_gather carries no gradient; the local block is swapped back in so gradients reach k.
    parts = [k if r == rank else blocks[r][: counts[r]] for r in range(world)]
    return torch.cat(parts), sum(counts[:rank])


def _distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def contrastive_loss(
    q: Tensor,
    k: Tensor,
    valid: Tensor,
    temperature: float = DEFAULT_TEMPERATURE,
    *,
    sample_index: Tensor | None = None,
    gather_negatives: bool = False,
    normalize: bool = True,
) -> Tensor:
    """InfoNCE between pooled superpoint and superpixel embeddings: Eq. 2 (and Eq. 5 for one frame).

    ``L = -1/V sum_i log( exp(<q_i, k_i>/tau) / sum_j exp(<q_i, k_j>/tau) )`` over the V valid rows.

    Args:
        q: (M, C) float anchors (3D superpoint embeddings).
        k: (M, C) float keys (2D superpixel embeddings, or another frame's superpoints).
        valid: (M,) bool rows to use as anchors and keys.
        temperature: tau > 0.
        sample_index: optional (M,) int64 sample of each row: negatives only from the same sample.
        gather_negatives: append the valid keys of every distributed rank as negatives.
        normalize: L2-normalise q and k first (cosine logits); False uses the rows as given.
    Returns:
        Scalar loss (0, still attached to the graph, when no row is valid).
    """
    _check_pair(q, k, valid)
    if temperature <= 0:
        raise ConfigError(f"temperature must be > 0, got {temperature}")
    if sample_index is not None and gather_negatives:
        raise ConfigError("sample_index (per-sample negatives) and gather_negatives exclude each other")
    qv, kv = q[valid], k[valid]
    if normalize:
        qv, kv = F.normalize(qv, dim=1), F.normalize(kv, dim=1)
    start = 0
    if gather_negatives and _distributed():
        kv, start = _gather_keys(kv)
    if qv.shape[0] == 0:
        logger.debug("contrastive_loss: no valid superpixel in this batch; returning 0")
        return (q.sum() + k.sum()) * 0.0
    logits = qv @ kv.T / temperature
    if sample_index is not None:
        if sample_index.shape != valid.shape:
            raise TrainerError(f"sample_index must be ({valid.shape[0]},), got {tuple(sample_index.shape)}")
        sv = sample_index[valid]
        logits = logits.masked_fill(sv.unsqueeze(1) != sv.unsqueeze(0), float("-inf"))
    targets = torch.arange(qv.shape[0], device=q.device) + start
    return F.cross_entropy(logits, targets)


def spatial_loss(
    qs: Sequence[Tensor],
    ks: Sequence[Tensor],
    valids: Sequence[Tensor],
    temperature: float = DEFAULT_TEMPERATURE,
    *,
    sample_indices: Sequence[Tensor] | None = None,
    gather_negatives: bool = False,
    normalize: bool = True,
) -> Tensor:
    """Spatial contrastive loss, Eq. 5, averaged over the frames (t, t - dt, t + dt in the paper).

    Args:
        qs, ks, valids: per frame, (M_f, C) superpoint and superpixel embeddings and (M_f,) bool.
        sample_indices: optional per-frame (M_f,) int64 sample of each row (see `contrastive_loss`).
        gather_negatives, normalize: as in `contrastive_loss`.
    Returns:
        Scalar mean of the per-frame losses.
    """
    frames = len(qs)
    if frames == 0 or not frames == len(ks) == len(valids):
        raise TrainerError(
            f"spatial_loss needs as many q, k and valid as frames; got {frames}, {len(ks)}, {len(valids)}"
        )
    if sample_indices is not None and len(sample_indices) != frames:
        raise TrainerError(f"sample_indices has {len(sample_indices)} entries for {frames} frames")
    losses = [
        contrastive_loss(
            qs[f],
            ks[f],
            valids[f],
            temperature,
            sample_index=None if sample_indices is None else sample_indices[f],
            gather_negatives=gather_negatives,
            normalize=normalize,
        )
        for f in range(frames)
    ]
    return torch.stack(losses).mean()


def dense_to_sparse_loss(q_dense: Tensor, q_sparse: Tensor, valid: Tensor, *, normalize: bool = True) -> Tensor:
    """Dense-to-sparse consistency, Eq. 4: ``1/V sum_i (1 - <q_i^d, q_i^t>)`` over the valid rows.

    With ``normalize`` (the default, and what the pretraining objective uses under every
    ``loss.normalize`` mode) <q^d, q^t> is a cosine: the value lies in [0, 2] and is 0 exactly when
    the dense and sparse superpoints point the same way. On un-normalised ``point_mean`` rows the raw
    dot product would be at most |q^d| |q^t| < 1, so identical superpoints would still cost
    1 - |q|^2 (docs/LOSSES.md, section 2).

    Args:
        q_dense: (M, C) superpoint embeddings of the multi-sweep (dense) cloud.
        q_sparse: (M, C) superpoint embeddings of the keyframe (sparse) cloud, same superpixel ids.
        valid: (M,) bool rows with points in both clouds.
        normalize: L2-normalise both first (then the value is in [0, 2]).
    Returns:
        Scalar loss (0 when no row is valid).
    """
    _check_pair(q_dense, q_sparse, valid)
    qd, qt = q_dense[valid], q_sparse[valid]
    if qd.shape[0] == 0:
        return (q_dense.sum() + q_sparse.sum()) * 0.0
    if normalize:
        qd, qt = F.normalize(qd, dim=1), F.normalize(qt, dim=1)
    return (1.0 - (qd * qt).sum(dim=1)).mean()


def temporal_loss(
    q_t: Tensor,
    q_t_dt: Tensor,
    valid: Tensor,
    temperature: float = DEFAULT_TEMPERATURE,
    *,
    sample_index: Tensor | None = None,
    gather_negatives: bool = False,
    normalize: bool = True,
) -> Tensor:
    """Intra-sensor temporal contrastive loss, Eq. 6, between superpoints of frames t and t + dt.

    Semantic superpixel ids are shared across time, so row i of both inputs is the same superpoint;
    ``valid`` must hold rows present in both frames. The paper averages this over +dt and -dt.

    Args:
        q_t, q_t_dt: (M, C) superpoint embeddings at t and t + dt (or t - dt).
        valid: (M,) bool.
        sample_index, gather_negatives, normalize: as in `contrastive_loss`.
    """
    return contrastive_loss(
        q_t,
        q_t_dt,
        valid,
        temperature,
        sample_index=sample_index,
        gather_negatives=gather_negatives,
        normalize=normalize,
    )


def cross_sensor_temporal_loss(
    q_t: Tensor,
    k_t_dt: Tensor,
    valid: Tensor,
    temperature: float = DEFAULT_TEMPERATURE,
    *,
    sample_index: Tensor | None = None,
    gather_negatives: bool = False,
    normalize: bool = True,
) -> Tensor:
    """Cross-sensor temporal contrastive loss, Eq. 7: superpoints at t against superpixels at t + dt.

    Args:
        q_t: (M, C) superpoint embeddings at t.
        k_t_dt: (M, C) superpixel embeddings at t + dt (or t - dt), same id space.
        valid: (M,) bool rows present in both.
        sample_index, gather_negatives, normalize: as in `contrastive_loss`.
    """
    return contrastive_loss(
        q_t,
        k_t_dt,
        valid,
        temperature,
        sample_index=sample_index,
        gather_negatives=gather_negatives,
        normalize=normalize,
    )
