"""The command line's values -> `AblationSettings` (so the click command stays thin)."""

from __future__ import annotations

from pathlib import Path

from superflow.schemas.errors import ConfigError
from superflow.trainer.ablate.grid import Grid, load_grid
from superflow.trainer.ablate.grids import named_grid, preset
from superflow.trainer.ablate.plan import PROBE_NAMES, AblationSettings, parse_row_data


def grid_from_option(text: str) -> Grid:
    """``--grid``: a named grid, or a path ending in .yaml / .yml."""
    if text.endswith((".yaml", ".yml")):
        if not Path(text).is_file():
            raise ConfigError(f"--grid {text}: no such file")
        return load_grid(text)
    return named_grid(text)


def settings_from_options(*, grid: str, data: Path, out: Path, seeds: int, probe: str, fraction: float,
                          preset_name: str, config: Path | None, probe_config: Path | None,
                          sets: tuple[str, ...], probe_sets: tuple[str, ...], row_data: tuple[str, ...],
                          device: str, threads: int) -> AblationSettings:
    """Every ``superflow-train ablate`` option but the ones choosing what runs (--cell, --only, --jobs)."""
    if probe not in PROBE_NAMES:
        raise ConfigError(f"--probe must be one of {sorted(PROBE_NAMES)}, got {probe!r}")
    return AblationSettings(
        grid=grid_from_option(grid).with_data({k: v.resolve() for k, v in parse_row_data(row_data).items()}),
        data=data.resolve(), out=out.resolve(), seeds=seeds, probes=PROBE_NAMES[probe], fraction=fraction,
        preset=preset(preset_name), pretrain_yaml=config, probe_yaml=probe_config, pretrain_set=sets,
        probe_set=probe_sets, device=device, threads=threads,
    )
