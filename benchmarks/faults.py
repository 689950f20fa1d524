"""Fault-injection soak of the pipeline (issue 12): bad inputs, kills, repairs, corrupt shards.

On a small seeded synthetic world: a clean run first; then rounds, each injecting its share of the N
faults (bad table records of every kind, corrupt or truncated point/label/image files, missing or
truncated sweeps; `fault_kinds.py`) into a fresh copy of the world, running the CLI with SIGKILLs of the
run's process group at random times and then to the end, checking every sample's fate, repairing the
inputs (the original bytes written back: new mtimes, as a user's re-extraction gives), re-running
plainly (again with kills) and comparing the output with the clean run's. Then a shard phase flips
four bytes in, or deletes, random chunks of the clean output and counts what `validate` catches.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/faults.py --faults 50 [--per-round 10] [--kills 1] [--seed 0]

Prints the table; nothing here asserts (this is a benchmark, not a test).
"""

from __future__ import annotations

import argparse
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import zarr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fault_kinds import Fault, World, draw_kinds, inject  # noqa: E402

CLI = "import sys; from superflow.cli import pipeline_main; sys.exit(pipeline_main())"
FAST = ("features.teacher.input_size=[56,112]",)


def run_cli(world: Path, out: Path, version: str, scheduler: str, kill_after: float | None = None) -> int | None:
    """One `superflow-pipeline run`; SIGKILL its process group after `kill_after` s (None: let it end)."""
    cmd = [sys.executable, "-c", CLI, "--log-level", "ERROR", "run", "--dataroot", str(world), "--version", version,
           "--out", str(out), "--scheduler", scheduler, "--workers", "2", "--no-progress", *FAST]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=kill_after if kill_after is not None else 900)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return None
    if proc.returncode not in (0, 1) or b"Traceback" in err:
        print(f"  run ended with {proc.returncode}: {err.decode()[-2000:]}", file=sys.stderr)
    return proc.returncode


def run_with_kills(world: Path, out: Path, version: str, scheduler: str, kills: int, span: float,
                   rng: random.Random) -> int:
    """`kills` runs killed at random times in (0.5 s, span), then one run to the end; its exit code."""
    for _ in range(kills):
        run_cli(world, out, version, scheduler, kill_after=rng.uniform(0.5, span))
    code = run_cli(world, out, version, scheduler)
    return -1 if code is None else code


def sample_fates(out: Path) -> dict[str, str]:
    """Sample token -> its frames.parquet status ("missing" when a written row's shard lacks it)."""
    fates = {}
    for row in pq.read_table(out / "frames.parquet").to_pylist():
        status = row["status"]
        if status == "ok":
            tokens = zarr.open_group(out / row["shard"], mode="r").attrs["sample_tokens"]
            if row["index_in_shard"] >= len(tokens) or tokens[row["index_in_shard"]] != row["sample_token"]:
                status = "missing"
        fates[row["sample_token"]] = status
    return fates


def same_output(a: Path, b: Path) -> tuple[int, int]:
    """(shards equal, shards in `a`), comparing every array and the attributes; frames.parquet too."""
    if not pq.read_table(a / "frames.parquet").equals(pq.read_table(b / "frames.parquet")):
        return 0, len(list((a / "shards").glob("*.zarr")))
    equal = total = 0
    for shard in sorted((a / "shards").glob("*.zarr")):
        total += 1
        other = b / "shards" / shard.name
        if not other.is_dir():
            continue
        ga, gb = zarr.open_group(shard, mode="r"), zarr.open_group(other, mode="r")
        same = ga.attrs.asdict() == gb.attrs.asdict() and _array_keys(ga) == _array_keys(gb)
        equal += same and all(np.array_equal(ga[k][...], gb[k][...]) for k in _array_keys(ga))
    return equal, total


def _array_keys(group: zarr.Group, prefix: str = "") -> list[str]:
    keys = [prefix + name for name, _ in group.arrays()]
    for name, sub in group.groups():
        keys += _array_keys(sub, f"{prefix}{name}/")
    return sorted(keys)


def fault_round(clean_world: Path, clean_out: Path, work: Path, args: argparse.Namespace, kinds: list[str],
                rng: random.Random, span: float) -> Counter:
    world_dir, out = work / "world", work / "out"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(clean_world, world_dir)  # copy2: mtimes kept, so only what a fault touches differs
    world = World(world_dir, args.version, args.sweeps).load()
    backups = {p: p.read_bytes() for p in world_dir.rglob("*") if p.is_file() and "superflow_gt" not in p.parts}
    faults = inject(world, rng, kinds)
    stats = Counter(faults=len(faults))
    stats.update(f"kind:{f.kind}" for f in faults)
    code = run_with_kills(world_dir, out, args.version, args.scheduler, args.kills, span, rng)
    fates = sample_fates(out)
    expected: dict[str, list[Fault]] = {}
    for fault in faults:
        for token in fault.samples:
            expected.setdefault(token, []).append(fault)
    for token, fate in fates.items():
        if token in expected:
            right = fate.startswith("quarantined") and any(f.reason in fate for f in expected[token])
            stats["faulted samples"] += 1
            stats["quarantined, right reason"] += right
            if not right:
                print(f"  WRONG {token}: {fate[:200]} (expected one of {[f.reason for f in expected[token]]})")
        elif fate != "ok":
            stats["quarantined, not faulted"] += 1
            print(f"  COLLATERAL {token}: {fate[:200]}")
    for fault in faults:  # a fault is caught when every sample it breaks is quarantined with a fitting reason
        caught = all(fates.get(t, "").startswith("quarantined") and any(f.reason in fates[t] for f in expected[t])
                     for t in fault.samples)
        stats["faults caught (all samples, right reason)"] += caught
        stats[f"caught:{fault.kind}"] += caught
    stats["samples lost"] += len(set(sample_fates(clean_out)) - set(fates)) + sum(f == "missing" for f in fates.values())
    stats["faulted run exit 1"] += code == 1
    for path, data in backups.items():  # the repair: every changed file gets its original bytes back
        if not path.is_file() or path.read_bytes() != data:
            path.write_bytes(data)
    code = run_with_kills(world_dir, out, args.version, args.scheduler, args.kills, span, rng)
    stats["repaired run exit 0"] += code == 0
    after = sample_fates(out)
    stats["samples lost"] += sum(f != "ok" for f in after.values()) + len(set(sample_fates(clean_out)) - set(after))
    equal, total = same_output(out, clean_out)
    stats["shards equal to clean"] += equal
    stats["shards"] += total
    return stats


def corrupt_shards(clean_out: Path, work: Path, trials: int, rng: random.Random) -> Counter:
    """Flip 4 bytes in the middle of a random chunk, or delete one; count what validate catches."""
    from superflow.pipeline.tools.validate import validate_output
    from superflow.schemas.errors import SuperFlowError

    out = work / "corrupt"
    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(clean_out, out)
    chunks = sorted(p for p in (out / "shards").rglob("*") if p.is_file() and "c" in p.relative_to(out).parts)
    stats: Counter = Counter()
    for i in range(trials):
        path = rng.choice(chunks)
        data = path.read_bytes()
        kind = "delete" if i % 2 else "flip"
        if kind == "delete":
            path.unlink()
        else:
            at = len(data) // 2
            path.write_bytes(data[:at] + bytes(b ^ 0xFF for b in data[at:at + 4]) + data[at + 4:])
        try:
            outcome = "passed silently" if validate_output(out).ok else "caught (validate FAILED)"
        except SuperFlowError:
            outcome = "caught (validate error message)"
        except Exception as exc:  # noqa: BLE001 - noticed, but as a traceback rather than a clear message
            print(f"  validate crashed on {kind} of {path.relative_to(out)}: {type(exc).__name__}: {str(exc)[:120]}")
            outcome = "validate crashed (no clear message)"
        stats[f"shard {kind}: trials"] += 1
        stats[f"shard {kind}: {outcome}"] += 1
        path.write_bytes(data)
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--faults", type=int, default=50, help="input faults in all (N)")
    parser.add_argument("--per-round", type=int, default=10, help="faults injected into each world copy")
    parser.add_argument("--kills", type=int, default=1, help="SIGKILLed runs before each run to the end")
    parser.add_argument("--shard-trials", type=int, default=None, help="shard corruptions (default: N)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=8)
    parser.add_argument("--scheduler", default="sync", help="sync | threads | processes")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/superflow_faults"))
    args = parser.parse_args()
    args.version, args.sweeps = "v1.0-trainval", 2
    from superflow.synth.config import SynthConfig
    from superflow.synth.generate import generate_world

    rng = random.Random(args.seed)
    args.workdir.mkdir(parents=True, exist_ok=True)
    clean_world, clean_out = args.workdir / "clean_world", args.workdir / "clean_out"
    if not (clean_world / args.version / "sample.json").is_file():
        generate_world(SynthConfig(out=clean_world, scenes=args.scenes, seed=args.seed, image_width=192,
                                   image_height=108, keyframes=args.keyframes, azimuth_steps=180))
    shutil.rmtree(clean_out, ignore_errors=True)
    started = time.time()
    assert run_cli(clean_world, clean_out, args.version, args.scheduler) == 0, "the clean run failed"
    span = time.time() - started
    print(f"clean run: {span:.1f} s for {len(sample_fates(clean_out))} samples ({args.scheduler} scheduler)")
    total: Counter = Counter()
    rounds = math.ceil(args.faults / args.per_round)
    kinds = draw_kinds(rng, args.faults)
    for r in range(rounds):
        share = kinds[r * args.per_round:(r + 1) * args.per_round]
        stats = fault_round(clean_world, clean_out, args.workdir / f"round{r}", args, share, rng, span)
        print(f"round {r}: {dict(stats)}")
        total.update(stats)
    total.update(corrupt_shards(clean_out, args.workdir, args.shard_trials or args.faults, rng))
    print(f"\n| {'check':<48} | {'count':>6} |\n| {'-' * 48} | {'-' * 5}: |")
    for key in sorted(k for k in total if not k.startswith(("kind:", "caught:"))):
        print(f"| {key:<48} | {total[key]:>6} |")
    print(f"\n| {'fault kind':<32} | injected | caught |\n| {'-' * 32} | -------: | -----: |")
    for key in sorted(k for k in total if k.startswith("kind:")):
        kind = key.split(":", 1)[1]
        print(f"| {kind:<32} | {total[key]:>8} | {total['caught:' + kind]:>6} |")
    print(f"\nN={args.faults} faults in {rounds} rounds, {args.kills} kill(s) per phase, seed {args.seed}; "
          f"{time.time() - started:.0f} s in all")


if __name__ == "__main__":
    main()
