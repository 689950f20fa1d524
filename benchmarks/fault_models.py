"""The model-file faults `faults.py` injects (issue 20.3): NaN or huge values in the files a run loads.

    sidecar_nan_std, sidecar_huge_mean   the superpixel ONNX model's sidecar (export-vfm --random-init --tiny)
    teacher_nan, teacher_huge            a tiny Hugging Face DINOv2 teacher's model.safetensors
    clusters_nan, clusters_huge          the feature_clusters fit the run stored in OUT/work

A damaged sidecar or teacher must stop the run in one line naming the file (exit 1) and change nothing
in OUT; the original file put back, the same command must give the clean run's output. A damaged fit
is the run's own output: the next run must say so (WARNING, naming the file) and refit it, giving the
clean run's shards.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from fault_runs import all_equal, error_line, listing, run_pipeline
from fault_scenarios import Outcome, Soak, lost

# A 4 x 8 grid of 14-pixel patches at FAST's [56, 112]; two blocks of width 32.
TINY_DINOV2 = {"hidden_size": 32, "num_hidden_layers": 2, "num_attention_heads": 4, "image_size": 56, "patch_size": 14}
CLUSTERS = ("superpixels.backend=feature_clusters", "superpixels.feature_clusters.k=6",
            "superpixels.feature_clusters.sample_images=10", "superpixels.feature_clusters.patches_per_image=64")
# kind -> a part of the refusal (or, for a fit, of the warning) that names what is wrong.
REASONS = {
    "sidecar_nan_std": "'std' must be a list of 3 finite numbers, got [nan, nan, nan]",
    "sidecar_huge_mean": "mean [1e+308, ",
    "teacher_nan": "holds 1 NaN or infinite values",
    "teacher_huge": "on a probe image",
    "clusters_nan": "centre values are NaN or infinite",
    "clusters_huge": "a centre has norm",
}


def model_files(soak: Soak) -> tuple[Path, Path]:
    """(the ONNX superpixel model, the HF teacher folder), made once into the soak's work folder."""
    folder = soak.work / "models"
    onnx, teacher = folder / "vfm.onnx", folder / "dinov2-tiny"
    if not (onnx.with_name("vfm.onnx.json")).is_file():
        cmd = [sys.executable, "-c", "import sys; from superflow.cli import pipeline_main; sys.exit(pipeline_main())",
               "--log-level", "ERROR", "export-vfm", "--arch", "segformer", "--random-init", "--tiny",
               "--input-size", "56x112", "--out", str(onnx)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, timeout=900)
    if not (teacher / "model.safetensors").is_file():
        import torch
        from transformers import Dinov2Config, Dinov2Model
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()  # its "Writing model shards" bar would land in the soak's table output
        torch.manual_seed(0)
        Dinov2Model(Dinov2Config(**TINY_DINOV2)).save_pretrained(str(teacher))
    return onnx, teacher


def model_overrides(soak: Soak) -> tuple[str, ...]:
    onnx, teacher = model_files(soak)
    return ("superpixels.backend=onnx", f"superpixels.onnx.model_path={onnx}", "features.teacher.name=hf",
            f"features.teacher.checkpoint={teacher}")


def _damaged(kind: str, path: Path) -> bytes:
    """The bytes of `path` (a sidecar, or model.safetensors) with the kind's bad values."""
    if kind.startswith("sidecar"):
        data = json.loads(path.read_text())
        if kind == "sidecar_nan_std":
            data["std"] = [float("nan")] * 3
        else:
            data["mean"][0] = 1e308
        return json.dumps(data).encode()  # json writes NaN as the bare token NaN, as a broken tool would
    from safetensors.torch import load_file, save

    state = load_file(str(path))
    if kind == "teacher_nan":
        key = next(k for k in sorted(state) if k.endswith("query.weight"))
        state[key][0, 0] = float("nan")
    else:
        state = {k: v * 1e30 if v.is_floating_point() else v for k, v in state.items()}
    return save(state, metadata={"format": "pt"})


def damaged_model(soak: Soak, kind: str) -> Outcome:
    """A sidecar or teacher with NaN or huge values: the run is refused naming the file, OUT unchanged;
    with the original file back the same command gives the clean run's output."""
    overrides = model_overrides(soak)
    clean = soak.clean("models", *overrides)
    onnx, teacher = model_files(soak)
    path = onnx.with_name("vfm.onnx.json") if kind.startswith("sidecar") else teacher / "model.safetensors"
    out = soak.fresh(kind, clean) / "out"
    # The output a user reads stays as it was; upstream stage outputs released by the clean run may be
    # recomputed into OUT/work before the stage that loads the model stops the run (they are kept for the next).
    before, original = listing(out, skip=(".lock", "work/")), path.read_bytes()
    path.write_bytes(_damaged(kind, path))
    try:
        ran = run_pipeline(soak.world, out, soak.version, *overrides, log_level="WARNING")
    finally:
        path.write_bytes(original)  # the repair: the file as it was released (a new mtime)
    line = error_line(ran.stderr)
    named = str(path) in line if kind.startswith("sidecar") else str(teacher) in line
    refused = ran.code == 1 and named and REASONS[kind] in line and "Traceback" not in ran.stderr
    unchanged = listing(out, skip=(".lock", "work/")) == before
    again = run_pipeline(soak.world, out, soak.version, *overrides)
    return Outcome(kind, refused and unchanged, lost(out, clean), again.code == 0 and all_equal(out, clean),
                   ran.left + again.left, line[:160] if not refused else f"nothing changed {unchanged}")


def damaged_fit(soak: Soak, kind: str) -> Outcome:
    """The stored feature_clusters fit with NaN or 3e38 centres: the next run (`--from-stage superpixels
    --force`, which labels every image again) warns naming the file and refits; shards equal the clean run's."""
    from superflow.pipeline.dag import ArtifactStore
    from superflow.pipeline.run.clusters import DATASET_UNIT, STEP_NAME, ClusterModel, read_cluster_model

    clean = soak.clean("clusters", *CLUSTERS)
    out = soak.fresh(kind, clean) / "out"
    store = ArtifactStore(out / "work")
    fit = read_cluster_model(store)
    bad = ClusterModel(np.full_like(fit.centroids, np.nan if kind == "clusters_nan" else 3e38), dict(fit.meta))
    dataclasses.replace(store, types=(ClusterModel,)).write_outputs(STEP_NAME, DATASET_UNIT, {"model": bad})
    where = store.data_path(STEP_NAME, DATASET_UNIT)
    ran = run_pipeline(soak.world, out, soak.version, *CLUSTERS, log_level="WARNING",
                       extra=("--from-stage", "superpixels", "--force"))
    warned = [line for line in ran.stderr.splitlines() if f"refitting the clusters: {where}" in line]
    caught = ran.code == 0 and bool(warned) and REASONS[kind] in warned[0] and "WARNING" in warned[0]
    refitted = np.array_equal(read_cluster_model(store).centroids, fit.centroids)
    return Outcome(kind, caught, lost(out, clean), refitted and all_equal(out, clean), ran.left,
                   (warned or [ran.stderr[-160:]])[0][-160:])


MODEL_KINDS = {"sidecar_nan_std": damaged_model, "sidecar_huge_mean": damaged_model, "teacher_nan": damaged_model,
               "teacher_huge": damaged_model, "clusters_nan": damaged_fit, "clusters_huge": damaged_fit}
