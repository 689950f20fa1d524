"""The run's model inputs: the superpixel backend and the frozen teacher, built on the worker.

Like the dataset (`superflow.pipeline.run.dataset_inputs`), the networks a stage uses reach it as inputs, so a
stage core is a pure function of what it is given:

    segmenter   the superpixel backend of `superpixels.backend` (for `feature_clusters`: over the
                teacher and the dataset's fitted centres, the run's step `clusters.py`)
    teacher     the frozen 2D teacher of `features.teacher`

Each is built once per worker process and config. Fingerprints: the size and mtime_ns of every file
the model reads (the ONNX model, its sidecar and text embeddings; the teacher's checkpoint, or an HF
teacher's config.json and safetensors) and the clusters' recipe, so re-exporting a model to the same
path re-runs the stages that use it, as a repaired data file does; the model's settings are in the
stage's config slice.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

from superflow.pipeline.base.errors import StageError
from superflow.pipeline.dag import ExternalInput, WorkUnit
from superflow.pipeline.dag.fingerprint import digest
from superflow.pipeline.datasets.files import file_stat
from superflow.pipeline.superpixels.settings import SuperpixelConfig
from superflow.pipeline.superpixels.onnx_sidecar import sidecar_path
from superflow.pipeline.teachers.inputs import teacher_files
from superflow.pipeline.teachers.settings import TeacherConfig

def file_stats(paths: tuple[str, ...]) -> str:
    """The digest of (path, size, mtime_ns) of each file, (path, None, None) where it is absent."""
    return digest([file_stat(path) for path in paths])


# Cached per process by settings and by the stat of the files read (`files`), so a model file replaced
# between two runs in one process (the sync scheduler, a notebook) is loaded and checked again.
@functools.lru_cache(maxsize=2)
def _teacher(config: TeacherConfig, files: str) -> Any:
    from superflow.pipeline.teachers.catalog import build_teacher

    return build_teacher(config)


@functools.lru_cache(maxsize=2)
def _segmenter(config: SuperpixelConfig, teacher: TeacherConfig, clusters_store: str | None, recipe: str,
               files: str) -> Any:
    from superflow.pipeline.superpixels.backends import make_segmenter

    if clusters_store is None:
        return make_segmenter(config)
    from superflow.pipeline.run.clusters import load_centroids

    teacher_model = _teacher(teacher, file_stats(teacher_files(teacher)))
    return make_segmenter(config, teacher=teacher_model, centroids=load_centroids(clusters_store, recipe))


@dataclass(frozen=True)
class ModelInputs:
    """Builds the run's models on the worker (picklable: only settings and paths travel)."""

    superpixels: SuperpixelConfig
    teacher_config: TeacherConfig
    clusters_store: str | None = None  # the store holding the fitted clusters, for feature_clusters
    clusters_recipe: str = ""

    def segmenter(self, unit: WorkUnit) -> Any:
        files = file_stats(self.segmenter_files() + teacher_files(self.teacher_config))
        return _segmenter(self.superpixels, self.teacher_config, self.clusters_store, self.clusters_recipe, files)

    def teacher(self, unit: WorkUnit) -> Any:
        return _teacher(self.teacher_config, self.teacher_fingerprint(unit))

    def segmenter_files(self) -> tuple[str, ...]:
        onnx = self.superpixels.onnx
        if self.superpixels.backend != "onnx" or onnx is None:
            return ()
        paths = [str(onnx.model_path), str(sidecar_path(onnx.model_path))]
        if onnx.text_embeddings:
            paths.append(str(onnx.text_embeddings))
        return tuple(paths)

    def segmenter_fingerprint(self, unit: WorkUnit) -> str:
        return digest({"files": file_stats(self.segmenter_files()), "clusters": self.clusters_recipe})

    def teacher_fingerprint(self, unit: WorkUnit) -> str:
        return file_stats(teacher_files(self.teacher_config))  # an HF folder: config.json + its safetensors

    def external(self, name: str, *, per_sample: bool = False) -> ExternalInput:
        """The graph input `name` (a layout's `RunInput` from this source), built once per unit."""
        models = {"segmenter": (self.segmenter, self.segmenter_fingerprint),
                  "teacher": (self.teacher, self.teacher_fingerprint)}
        if name not in models or per_sample:
            raise StageError(f"the model input side builds no per-{'sample' if per_sample else 'unit'} {name!r}; "
                             f"it builds {', '.join(models)} once per unit")
        load, fingerprint = models[name]
        # A bad model file is no sample's fault: it stops the run with its reason instead of quarantining all.
        return ExternalInput(load=load, fingerprint=fingerprint, stops_run=True)
