"""The superpixel backends' settings: plain frozen dataclasses, importable without any backend.

`superflow.pipeline.run.settings` builds the pipeline's config from these; the backends
(`slic.py`, `onnx_backend.py`, `clusters.py`, `ground_truth.py`) import them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superflow.pipeline.base.errors import SuperpixelError

# Every name `superpixels.backend` accepts (the factory: `superflow.pipeline.superpixels.backends.make_segmenter`).
BACKEND_NAMES = ("feature_clusters", "onnx", "slic", "slic_fast", "synthetic_gt")
FEATURE_CLUSTERS = "feature_clusters"
SYNTHETIC_GT = "synthetic_gt"


@dataclass(frozen=True)
class SlicConfig:
    """SLIC parameters; defaults are SLidR's (`superpixel_segmenter.py`, full image).

    Attributes:
        n_segments: approximate number of superpixels per image (skimage keeps fewer after its grid
            rounding and connectivity step: about 100-115 on a 1600x900 street image).
        compactness: m, the weight of space against Lab colour (higher is squarer).
        sigma: Gaussian smoothing in pixels of the full image, applied before clustering.
        max_num_iter: k-means iterations.
    """

    n_segments: int = 150
    compactness: float = 6.0
    sigma: float = 3.0
    max_num_iter: int = 10

    def __post_init__(self) -> None:
        if self.n_segments < 1 or self.max_num_iter < 1:
            raise SuperpixelError(f"n_segments and max_num_iter must be >= 1, got {self}")
        if self.compactness <= 0 or self.sigma < 0:
            raise SuperpixelError(f"compactness must be > 0 and sigma >= 0, got {self}")


@dataclass(frozen=True)
class FastSlicConfig:
    """The coarse-to-fine fast path.

    Attributes:
        slic: the SLIC parameters, given at full resolution as for the reference.
        downscale: integer shrink factor of step 1 (1 runs the reference at full resolution; with
            the half-size pass an odd factor is taken one lower). With reach 2 the refinement
            recovers what a factor of 10 loses: at 10 against 8 the coarse SLIC costs 0.64 as much
            and the benchmarks' boundary recall, ASA and explained variation stay the same or rise
            at fewer segments.
        min_coarse_step: smallest grid step (pixels between seeds) allowed on the coarse image; on
            small images the factor drops so that SLIC still sees each superpixel as a patch of at
            least this width (1600x900 with 150 segments has a 98 px step: factors up to 12 pass).
        refine: whether step 3 runs (False leaves the blocky upsampled labels).
        refine_reach: how many coarse cells a boundary may move in step 3 (coarse SLIC often puts a
            boundary more than one cell from the edge full-resolution SLIC finds).
        half_resolution_pass: refine on a half-size image (needs downscale >= 4), where the band
            holds a quarter of the pixels; much cheaper than a wide full-resolution band.
        full_resolution_pass: after the half-size pass, settle the last pixels at full resolution,
            so boundaries are exact to the pixel instead of to two. Off, the half-size labels are
            upsampled: ~23 % fewer instructions, 14-39 % less time in the benchmarks; on 1600x900
            images their explained variation is ~0.005-0.01 lower, ASA ~0.003 lower and boundary
            recall ~0.03 lower, all above the reference's (benchmarks/README.md). Ignored without
            the half pass.
        refine_sigma: Gaussian smoothing (full-resolution pixels; halved on the half-size image) of
            the image the last refinement pass reads; it keeps noise and texture from flipping
            single pixels along boundaries (at 0 the boundary density doubles and inflates boundary
            recall; 1.5 keeps it near the reference's density).
    """

    slic: SlicConfig = SlicConfig()
    downscale: int = 10
    min_coarse_step: float = 8.0
    refine: bool = True
    refine_reach: int = 2
    half_resolution_pass: bool = True
    full_resolution_pass: bool = False
    refine_sigma: float = 1.5

    def __post_init__(self) -> None:
        if self.refine_reach < 1:
            raise SuperpixelError(f"refine_reach must be >= 1 cell, got {self.refine_reach}")
        if self.downscale < 1:
            raise SuperpixelError(f"downscale must be an integer >= 1, got {self.downscale}")
        if self.min_coarse_step <= 0 or self.refine_sigma < 0:
            raise SuperpixelError(f"min_coarse_step must be > 0 and refine_sigma >= 0, got {self}")


@dataclass(frozen=True)
class OnnxConfig:
    """Where the model is and how to run it.

    Attributes:
        model_path: the ``.onnx`` file.
        text_embeddings: ``.npy`` (K, D) float text-prompt embeddings; required for an
            ``embeddings`` model, rejected for a ``logits`` model.
        providers: onnxruntime execution providers in order of preference, or None for the fastest
            available among TensorRT, CUDA, CPU.
        input_size: (H, W) fed to a model whose spatial size is dynamic; None feeds each image at its
            native size. Ignored (with a check) when the model's size is fixed.
        batch_size: images per forward pass (capped by a fixed batch dimension in the model).
        mean, std: per-channel RGB normalisation of pixel / 255; None takes the sidecar's, else the
            ImageNet values.
        threads: onnxruntime intra-op threads (0 lets onnxruntime choose).
    """

    model_path: str
    text_embeddings: str | None = None
    providers: tuple[str, ...] | None = None
    input_size: tuple[int, int] | None = None
    batch_size: int = 6
    mean: tuple[float, float, float] | None = None
    std: tuple[float, float, float] | None = None
    threads: int = 0

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.threads < 0:
            raise SuperpixelError(f"batch_size must be >= 1 and threads >= 0, got {self}")
        if self.input_size is not None and (len(self.input_size) != 2 or min(self.input_size) < 1):
            raise SuperpixelError(f"input_size must be (H, W) with positive sides, got {self.input_size}")
        bad_mean = self.mean is not None and len(self.mean) != 3
        bad_std = self.std is not None and (len(self.std) != 3 or min(self.std) <= 0)
        if bad_mean or bad_std:
            raise SuperpixelError(f"mean and std need 3 values each, std > 0; got {self.mean}, {self.std}")


@dataclass(frozen=True)
class FeatureClustersConfig:
    """The `feature_clusters` backend's settings (the teacher is `features.teacher`).

    Attributes:
        k: number of clusters, the size of the class id space of the shards.
        sample_images: camera images drawn (seeded, over all keyframes and cameras) to fit k-means on.
        patches_per_image: patch features drawn per sampled image (all of them when the grid is smaller).
        seed: seeds the image sample, the patch sample and k-means++.
        max_iter: at most this many Lloyd iterations.
        tol: Lloyd stops when no centre moves by more than tol x the features' RMS spread.
    """

    k: int = 16
    sample_images: int = 48
    patches_per_image: int = 512
    seed: int = 0
    max_iter: int = 50
    tol: float = 1e-4

    def check(self) -> None:
        """Raise SuperpixelError naming the key when a setting is out of range."""
        for key, value, low in (("k", self.k, 2), ("sample_images", self.sample_images, 1),
                                ("patches_per_image", self.patches_per_image, 1), ("max_iter", self.max_iter, 1)):
            if value < low:
                raise SuperpixelError(f"superpixels.feature_clusters.{key} must be >= {low}, got {value}")
        if self.k > int(np.iinfo(np.int16).max):
            raise SuperpixelError(f"superpixels.feature_clusters.k={self.k} does not fit the int16 class ids")


@dataclass(frozen=True)
class SuperpixelConfig:
    """The superpixel stage's slice of the config.

    Attributes:
        backend: one of `BACKENDS`.
        slic: parameters of the "slic" reference.
        slic_fast: parameters of the "slic_fast" path (its own `slic` field holds the SLIC ones).
        onnx: model settings, required when backend == "onnx".
        feature_clusters: k-means settings of the "feature_clusters" backend (its teacher is
            `features.teacher`).
    """

    backend: str = "slic_fast"
    slic: SlicConfig = SlicConfig()
    slic_fast: FastSlicConfig = FastSlicConfig()
    onnx: OnnxConfig | None = None
    feature_clusters: FeatureClustersConfig = FeatureClustersConfig()


def reads_truth(config: SuperpixelConfig) -> bool:
    """Whether the backend reads the cameras' annotation maps instead of (only) their pixels."""
    return config.backend == SYNTHETIC_GT
