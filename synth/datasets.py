"""The synthetic world's entry in a dataset catalog: what `superflow-pipeline` adds to the production
adapters of `superflow.pipeline.datasets.catalog.ADAPTERS` (`SYNTHETIC`, `ALL_ADAPTERS`).

`dataset.name=synthetic` (`--dataset synthetic`) reads a world `superflow-pipeline synth` wrote with
its annotation maps (`adapter.SyntheticAdapter`); `--dataset nuscenes` reads the same world as the
plain nuScenes dataset it also is.
"""

from __future__ import annotations

from superflow.pipeline.datasets.adapter import DatasetAdapter
from superflow.pipeline.datasets.catalog import ADAPTERS, AdapterEntry, AdapterOptions, no_label_config
from superflow.schemas.errors import ConfigError


def _open_synthetic(options: AdapterOptions) -> DatasetAdapter:
    from superflow.synth.adapter import SyntheticAdapter

    if options.split:
        raise ConfigError(f"dataset.split={options.split!r}: the synthetic world has no splits; give scenes as "
                          "dataset.scenes=[...] and leave dataset.split empty")
    no_label_config(options, "the synthetic world")
    return SyntheticAdapter(options.dataroot, options.version, num_sweeps=options.num_sweeps, scenes=options.scenes)


SYNTHETIC = AdapterEntry("synthetic", "the synthetic world (superflow.synth): nuScenes tables plus per-camera "
                         "annotation maps, for superpixels.backend=synthetic_gt",
                         ("{version}/*.json",), _open_synthetic)
ALL_ADAPTERS: tuple[AdapterEntry, ...] = (*ADAPTERS, SYNTHETIC)
