"""Grids, plans and the spread test, without training: which rows run where, shared cells, requests, job shares."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest
import yaml

from superflow.schemas.errors import ConfigError
from superflow.trainer.ablate.grid import load_grid
from superflow.trainer.ablate.grids import named_grid
from superflow.trainer.ablate.plan import AblationSettings, make_plan, parse_cell, select_units
from superflow.trainer.ablate.grids import preset
from superflow.trainer.ablate.options import settings_from_options
from superflow.trainer.ablate.plan import parse_row_data
from superflow.trainer.ablate.stats import Spread, difference, pooled_std, summarize


def shards_with(source: Path, folder: Path, **pipeline: object) -> Path:
    """A copy of ``source`` whose config.yaml records the pipeline settings given (dotted keys, '.' as '__')."""
    target = Path(shutil.copytree(source, folder))
    settings: dict = {"dataset": {"dataroot": str(folder / "world")}}
    for key, value in pipeline.items():
        node = settings
        *parents, last = key.split("__")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    (target / "config.yaml").write_text(yaml.safe_dump(settings), encoding="utf-8")
    return target


@pytest.fixture(scope="module")
def vc_on(ablate_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shards_with(ablate_data, tmp_path_factory.mktemp("on") / "shards", unify__view_consistency=True,
                       calibrate__dt_s=0.5)


@pytest.fixture(scope="module")
def vc_off(ablate_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return shards_with(ablate_data, tmp_path_factory.mktemp("off") / "shards", unify__view_consistency=False,
                       calibrate__dt_s=0.5)


def plan_for(grid: str, data: Path, out: Path, *row_data: str, seeds: int = 3):  # type: ignore[no-untyped-def]
    settings = settings_from_options(grid=grid, data=data, out=out, seeds=seeds, probe="both", fraction=0.01,
                                     preset_name="demo", config=None, probe_config=None, sets=("optim.epochs=1",),
                                     probe_sets=(), row_data=row_data, device="cpu", threads=1)
    return make_plan(settings)


def test_components_needs_shards_without_view_consistency_for_its_baseline(vc_on: Path, vc_off: Path,
                                                                          tmp_path: Path) -> None:
    alone = plan_for("components", vc_on, tmp_path)
    baseline = alone.rows[0]
    assert baseline.skip is not None and "unify.view_consistency=false" in baseline.skip
    assert "has unify.view_consistency=true" in baseline.skip and "--row-data baseline=DIR" in baseline.skip
    plan = plan_for("components", vc_on, tmp_path, f"baseline={vc_off}")
    assert [p.skip for p in plan.rows] == [None] * 6
    assert plan.units["baseline/seed-0"].data == vc_off.resolve() and plan.units["vc/seed-0"].data == vc_on.resolve()
    # +TV trains what +CTL trains: it reads those cells, with voting; 5 trained rows x 3 seeds.
    tv = plan.rows[-1]
    assert tv.owner == "ctl" and tv.row.voting and tv.units == ("ctl/seed-0", "ctl/seed-1", "ctl/seed-2")
    assert len(plan.units) == 15
    # Probes always train and evaluate on --data, whatever the row pretrains on.
    assert {c.data for u in plan.units.values() for c in u.cells} == {vc_on.resolve()}
    ctl = plan.units["ctl/seed-2"].config
    assert (ctl.loss.d2s, ctl.loss.itl, ctl.loss.ctl, ctl.data.temporal, ctl.run.seed) == (True, True, True, True, 2)
    base = plan.units["baseline/seed-0"].config
    assert (base.loss.d2s, base.loss.itl, base.loss.ctl, base.data.temporal, base.data.dense) == (False,) * 5
    on_off = plan_for("components", vc_off, tmp_path)
    assert on_off.rows[0].skip is None and all("view_consistency=true" in (p.skip or "") for p in on_off.rows[1:])


def test_shards_without_config_are_not_trusted_unless_given(ablate_data: Path, vc_on: Path, tmp_path: Path) -> None:
    plan = plan_for("components", ablate_data, tmp_path, f"baseline={ablate_data}")
    assert plan.rows[0].skip is None  # given explicitly: trusted, with a warning
    assert all("cannot check" in (p.skip or "") for p in plan.rows[1:])


def test_sweeps_rows_beyond_the_stored_sweeps_say_what_to_make(vc_on: Path, tmp_path: Path) -> None:
    plan = plan_for("sweeps", vc_on, tmp_path)
    assert [p.skip is None for p in plan.rows] == [True, True, False, False]
    assert "needs 5 previous sweeps" in plan.rows[2].skip and "sweeps.num_sweeps=5" in plan.rows[2].skip
    assert plan.units["sweeps-1/seed-0"].config.data.max_dense_sweeps == 1


def test_timespan_and_teacher_rows(vc_on: Path, tmp_path: Path) -> None:
    timespan = plan_for("timespan", vc_on, tmp_path, seeds=1)
    assert [p.row.name for p in timespan.rows if p.skip is None] == ["single-frame", "prev-0.5s", "both-0.5s"]
    assert timespan.units["prev-0.5s/seed-0"].config.loss.temporal_neighbours == "prev"
    assert "calibrate.dt_s=1.0" in timespan.rows[3].skip
    dt = shards_with(vc_on, tmp_path / "dt1", calibrate__dt_s=1.0)
    assert plan_for("timespan", vc_on, tmp_path, f"both-1.0s={dt}", seeds=1).rows[3].skip is None
    teacher = plan_for("teacher", vc_on, tmp_path, f"vit-b={vc_on}", seeds=1)
    assert [p.skip is None for p in teacher.rows] == [False, False, True, False]
    assert "dinov2_vits14" in teacher.rows[1].skip


def test_requests_name_the_shards_by_content_not_by_path(vc_on: Path, tmp_path: Path) -> None:
    here = plan_for("components", vc_on, tmp_path / "a", f"baseline={vc_on}", seeds=1)
    moved = shards_with(vc_on, tmp_path / "elsewhere", unify__view_consistency=True, calibrate__dt_s=0.5)
    there = plan_for("components", moved, tmp_path / "b", f"baseline={moved}", seeds=1)
    assert here.units["vc/seed-0"].request == there.units["vc/seed-0"].request  # dataroot and folders differ
    assert here.units["vc/seed-0"].cells[0].request == there.units["vc/seed-0"].cells[0].request
    other = shards_with(vc_on, tmp_path / "other", unify__view_consistency=True, calibrate__dt_s=0.5,
                        sweeps__num_sweeps=3)
    third = plan_for("components", other, tmp_path / "c", f"baseline={other}", seeds=1)
    assert third.units["vc/seed-0"].request["data"] != here.units["vc/seed-0"].request["data"]
    pretrain = here.units["vc/seed-0"].request["pretrain"]
    assert "run.device" not in pretrain and "run.max_steps" in pretrain  # where it runs is not the request; where it stops is


def test_job_shares_cover_every_unit_once(vc_on: Path, vc_off: Path, tmp_path: Path) -> None:
    plan = plan_for("components", vc_on, tmp_path, f"baseline={vc_off}")
    shares = [[u.key for u in select_units(plan, cell=(i, 4))] for i in range(4)]
    everything = [key for share in shares for key in share]
    assert sorted(everything) == sorted(plan.units) and len(everything) == len(set(everything))
    assert [u.key for u in select_units(plan, only=("tv",))] == ["ctl/seed-0", "ctl/seed-1", "ctl/seed-2"]
    with pytest.raises(ConfigError, match="no row 'nope'"):
        select_units(plan, only=("nope",))


@pytest.mark.parametrize("text", ["3", "4/4", "-1/2", "a/b", "1/0"])
def test_cell_option_is_checked(text: str) -> None:
    with pytest.raises(ConfigError, match="--cell"):
        parse_cell(text)


def test_row_data_option_is_checked() -> None:
    assert parse_row_data(("a=/x", "b=y")) == {"a": Path("/x"), "b": Path("y")}
    for bad in (("a",), ("=x",), ("a=x", "a=y")):
        with pytest.raises(ConfigError, match="--row-data"):
            parse_row_data(bad)
    with pytest.raises(ConfigError, match="no row 'nope'"):
        named_grid("components").with_data({"nope": Path("/x")})


def test_grid_files(tmp_path: Path, vc_on: Path) -> None:
    path = tmp_path / "grid.yaml"
    path.write_text(yaml.safe_dump({"base": {"pretrain": ["optim.epochs=1"]}, "rows": [
        {"name": "a", "overrides": ["loss.d2s=false", "data.dense=false"], "data": "../shards"},
        {"name": "b", "label": "B!", "voting": True, "probe": ["optim.epochs=3"]},
        {"name": "floor", "init": "random"}]}))
    grid = load_grid(path)
    assert grid.name == "grid" and grid.pretrain == ("optim.epochs=1",) and grid.rows[1].title == "B!"
    assert grid.rows[0].data == (tmp_path.parent / "shards").resolve()
    plan = make_plan(AblationSettings(grid=grid.with_data({"a": vc_on}), data=vc_on, out=tmp_path / "o", seeds=1,
                                      preset=preset("demo")))
    assert plan.units["floor/seed-0"].config is None and plan.units["floor/seed-0"].cells[0].config.run.seed == 0
    assert plan.units["b/seed-0"].cells[0].config.optim.epochs == 3
    bad = {"rows": [{"name": "a", "overide": []}]}, {"rows": [{"name": "a b"}]}, {"rows": [{"name": "a"}, {"name": "a"}]}
    for document, message in zip(bad, ("unknown keys", "folder-safe", "more than once")):
        path.write_text(yaml.safe_dump(document))
        with pytest.raises(ConfigError, match=message):
            load_grid(path)
    path.write_text(yaml.safe_dump({"rows": [{"name": "a", "overrides": ["loss.nope=1"]}]}))
    with pytest.raises(ConfigError, match="ablation row a, pretraining config"):
        make_plan(AblationSettings(grid=load_grid(path), data=vc_on, out=tmp_path / "o", seeds=1))


def test_spread_test_known_answers() -> None:
    a, b, c = summarize([1.0, 2.0, 3.0]), summarize([2.0, 3.0, 4.0]), summarize([4.0, 5.0, 6.0])
    assert a == Spread(3, 2.0, 1.0) and pooled_std(a, b) == 1.0
    inside, beyond = difference(a, b), difference(a, c)
    assert (inside.delta, inside.spread, inside.beyond) == (1.0, 2.0, False)
    assert (beyond.delta, beyond.spread, beyond.beyond) == (3.0, 2.0, True)
    # Unequal spreads pool by degrees of freedom: sqrt((2 * 1 + 1 * 8) / 3).
    d = summarize([0.0, 4.0])
    assert math.isclose(pooled_std(a, d), math.sqrt(10 / 3)) and math.isclose(d.std, math.sqrt(8))
    one = summarize([5.0])
    assert one.std is None and difference(one, summarize([7.0])).beyond is None  # no spread to compare with
    assert summarize([]) is None
