"""Fault-injection soak of the pipeline and trainer (issues 12 and 20): N faults, one table, exit 1 on a miss.

On a small seeded synthetic world, after a clean run, N fault kinds are drawn (every kind once while N
allows, the rest at random, input kinds twice as often as the costlier scenarios) and injected in the
drawn order:

- input faults (`fault_kinds.py`: bad table rows, corrupt or truncated point/label/image files, missing
  or truncated sweeps, a FIFO for a JPEG, a link to /dev/zero for a point file) are batched into rounds:
  each round damages a fresh copy of the world, runs the CLI with SIGKILLs of its process group at random
  times and then to the end, checks every sample's fate, repairs the inputs (the original bytes back:
  new mtimes, as a user's re-extraction gives), re-runs plainly (again with kills) and compares the
  output with the clean run's;
- scenarios, one at a time (`fault_scenarios.py`, `fault_models.py`): a deleted group or work-store
  file, a user's folder or link under OUT/shards, a layout switch on one OUT, a SIGKILL of the driver
  alone, two `superflow-train pretrain` on one --out at once, NaN or huge values in an ONNX sidecar, a
  teacher checkpoint or the stored clusters fit.

Every command runs in its own session under a time limit (a hang is a miss) and whatever of it is still
alive 15 s after it ended is counted (and killed). Then a shard phase flips four bytes in, or deletes,
random chunks of the clean output and counts what `validate` catches.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/faults.py --faults 50 [--per-round 10] [--kills 1] [--seed 0]

Prints the table; exits 1 when any fault was not caught with its reason, a sample was lost, an output
after repair differs from the clean run's, a process was left behind, a run hung or a shard corruption
passed `validate`.
"""

from __future__ import annotations

import argparse
import random
import shutil
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fault_kinds import FILE_KINDS, ROW_KINDS, WEIGHTS, Fault, World, inject, repair  # noqa: E402
from fault_models import MODEL_KINDS  # noqa: E402
from fault_runs import Ran, all_equal, run_pipeline, sample_fates  # noqa: E402
from fault_scenarios import SCENARIOS, Outcome, Soak  # noqa: E402

INPUT_KINDS = ROW_KINDS + FILE_KINDS
SCENARIO_KINDS = {**SCENARIOS, **MODEL_KINDS}
SCENARIO_WEIGHT = 0.5


def draw_kinds(rng: random.Random, n: int, allowed: list[str]) -> list[str]:
    """`n` fault kinds of `allowed`: every kind once (while n allows), the rest drawn by weight; shuffled."""
    kinds = list(allowed)
    rng.shuffle(kinds)
    weights = [SCENARIO_WEIGHT if k in SCENARIO_KINDS else WEIGHTS.get(k, 1.0) for k in kinds]
    drawn = kinds[:n] + rng.choices(kinds, weights=weights, k=max(0, n - len(kinds)))
    rng.shuffle(drawn)
    return drawn


def run_with_kills(soak: Soak, world: Path, out: Path, kills: int, span: float) -> tuple[Ran, int]:
    """`kills` runs killed at random times in (0.5 s, span), then one to the end: (its end, processes left)."""
    left = sum(run_pipeline(world, out, soak.version, kill_after=soak.rng.uniform(0.5, span)).left
               for _ in range(kills))
    ran = run_pipeline(world, out, soak.version)
    return ran, left + ran.left


def judge(faults: list[Fault], fates: dict[str, str], stats: Counter) -> list[bool]:
    """Whether each fault is caught: every sample it breaks quarantined with a reason of a fault on it."""
    expected: dict[str, list[Fault]] = {}
    for fault in faults:
        for token in fault.samples:
            expected.setdefault(token, []).append(fault)

    def right(token: str) -> bool:
        fate = fates.get(token, "")
        return fate.startswith("quarantined") and any(f.reason in fate for f in expected[token])

    for token, fate in fates.items():
        if token not in expected and fate != "ok":
            stats["collateral quarantines"] += 1
            print(f"  COLLATERAL {token}: {fate[:200]}")
        elif token in expected and not right(token):
            print(f"  WRONG {token}: {fate[:200]} (expected one of {[f.reason for f in expected[token]]})")
    return [all(right(t) for t in fault.samples) for fault in faults]


def input_round(soak: Soak, index: int, kinds: list[str], kills: int, span: float) -> tuple[list[Outcome], Counter]:
    """One world copy with `kinds` injected, run with kills, repaired, run again: an Outcome per fault
    (a round's faults share its runs, so its equality and leftover processes are theirs)."""
    folder = soak.fresh(f"round{index}")
    world_dir, out = folder / "world", folder / "out"
    shutil.copytree(soak.world, world_dir, symlinks=True)  # copy2: mtimes kept, so only what a fault touches differs
    backups = {p: p.read_bytes() for p in world_dir.rglob("*") if p.is_file() and "superflow_gt" not in p.parts}
    faults = inject(World(world_dir, soak.version, 2).load(), soak.rng, kinds)
    stats: Counter = Counter()
    ran, left = run_with_kills(soak, world_dir, out, kills, span)
    stats["runs hung"] += ran.hung
    stats["faulted runs not exit 1"] += ran.code != 1
    fates = sample_fates(out)
    caught = judge(faults, fates, stats)
    repair(backups)
    again, left_again = run_with_kills(soak, world_dir, out, kills, span)
    stats["runs hung"] += again.hung
    stats["repaired runs not exit 0"] += again.code != 0
    after, clean = sample_fates(out), sample_fates(soak.out)
    lost = {t for t in clean if fates.get(t) in (None, "missing") or after.get(t) != "ok"}
    touched = set().union(*(f.samples for f in faults))
    stats["samples lost, no fault touched"] += len(lost - touched)
    stats["processes left"] += left + left_again
    equal = all_equal(out, soak.out)
    return [Outcome(f.kind, c, len(lost & f.samples), equal, left + left_again) for f, c in zip(faults, caught)], stats


def run_soak(soak: Soak, kinds: list[str], args: argparse.Namespace, span: float) -> tuple[list[Outcome], Counter]:
    """Every drawn kind in order: input kinds batched into rounds of `args.per_round`, scenarios alone."""
    outcomes: list[Outcome] = []
    stats: Counter = Counter()
    batch: list[str] = []
    rounds = 0

    def flush() -> None:
        nonlocal rounds
        if batch:
            started = time.time()
            found, counts = input_round(soak, rounds, list(batch), args.kills, span)
            outcomes.extend(found)
            stats.update(counts)
            print(f"round {rounds}: {sum(o.caught for o in found)}/{len(found)} caught, {dict(counts)}, "
                  f"{time.time() - started:.0f} s", flush=True)
            rounds += 1
            batch.clear()

    for kind in kinds:
        if kind in SCENARIO_KINDS:
            started = time.time()
            outcome = SCENARIO_KINDS[kind](soak, kind)
            outcomes.append(outcome)
            stats["processes left"] += outcome.left
            print(f"{kind}: caught {outcome.caught}, lost {outcome.lost}, equal {outcome.equal}, left {outcome.left}; "
                  f"{outcome.note} ({time.time() - started:.0f} s)", flush=True)
        else:
            batch.append(kind)
            if len(batch) == args.per_round:
                flush()
    flush()
    stats["rounds"] = rounds
    return outcomes, stats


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


def print_table(outcomes: list[Outcome], stats: Counter) -> list[str]:
    """The markdown table, one row per kind and a totals row; returns the failed checks."""
    print("\n| fault kind | injected | caught, right reason | samples lost | equal after repair | processes left |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for kind in sorted({o.kind for o in outcomes}):
        mine = [o for o in outcomes if o.kind == kind]
        left = max(o.left for o in mine) if kind in INPUT_KINDS else sum(o.left for o in mine)
        print(f"| {kind} | {len(mine)} | {sum(o.caught for o in mine)} | {sum(o.lost for o in mine)} | "
              f"{sum(o.equal for o in mine)} | {left}{'*' if kind in INPUT_KINDS else ''} |")
    lost = sum(o.lost for o in outcomes) + stats["samples lost, no fault touched"]
    caught, equal = sum(o.caught for o in outcomes), sum(o.equal for o in outcomes)
    print(f"| **total** | **{len(outcomes)}** | **{caught}** | **{lost}** | **{equal}** | "
          f"**{stats['processes left']}** |")
    print("\n\\* input kinds share their round's runs: their 'equal after repair' and 'processes left' are the round's "
          "(the total counts each round once).")
    failed = [f"{len(outcomes) - caught} not caught"] if caught < len(outcomes) else []
    failed += [f"{lost} samples lost"] if lost else []
    failed += [f"{len(outcomes) - equal} not equal after repair"] if equal < len(outcomes) else []
    failed += [f"{stats[k]} {k}" for k in ("processes left", "runs hung", "collateral quarantines",
                                           "faulted runs not exit 1", "repaired runs not exit 0") if stats[k]]
    return failed


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--faults", type=int, default=50, help="faults in all (N)")
    parser.add_argument("--per-round", type=int, default=10, help="input faults injected into each world copy")
    parser.add_argument("--kills", type=int, default=1, help="SIGKILLed runs before each input round's run to the end")
    parser.add_argument("--shard-trials", type=int, default=None, help="shard corruptions (default: N)")
    parser.add_argument("--kinds", default="", help="comma-separated kinds to draw from (default: every kind)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--keyframes", type=int, default=8)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/superflow_faults"))
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    version = "v1.0-trainval"
    from superflow.synth.config import SynthConfig
    from superflow.synth.generate import generate_world

    allowed = [k for k in args.kinds.split(",") if k] or [*INPUT_KINDS, *SCENARIO_KINDS]
    unknown = sorted(set(allowed) - set(INPUT_KINDS) - set(SCENARIO_KINDS))
    if unknown:
        sys.exit(f"unknown fault kinds {unknown}; known: {sorted([*INPUT_KINDS, *SCENARIO_KINDS])}")
    rng = random.Random(args.seed)
    args.workdir.mkdir(parents=True, exist_ok=True)
    clean_world = args.workdir / "clean_world"
    if not (clean_world / version / "sample.json").is_file():
        generate_world(SynthConfig(out=clean_world, scenes=args.scenes, seed=args.seed, image_width=192,
                                   image_height=108, keyframes=args.keyframes, azimuth_steps=180))
    started = time.time()
    soak = Soak(clean_world, args.workdir / "clean-default" / "out", version, args.workdir, rng)
    soak.out = soak.clean("default")
    span = time.time() - started
    print(f"clean run: {span:.1f} s for {len(sample_fates(soak.out))} samples (sync scheduler)", flush=True)
    outcomes, stats = run_soak(soak, draw_kinds(rng, args.faults, allowed), args, span)
    shards = corrupt_shards(soak.out, args.workdir, args.shard_trials or args.faults, rng)
    failed = print_table(outcomes, stats)
    print("\n| shard corruption | count |\n| --- | ---: |")
    for key in sorted(shards):
        print(f"| {key} | {shards[key]} |")
    failed += [f"{shards[k]} {k}" for k in shards if "silently" in k or "crashed" in k]
    print(f"\nN={len(outcomes)} faults ({stats['rounds']} input rounds of up to {args.per_round}, {args.kills} kill(s) "
          f"per phase), seed {args.seed}; {time.time() - started:.0f} s in all")
    if failed:
        print(f"FAILED: {'; '.join(failed)}")
        sys.exit(1)
    print("every check passed")


if __name__ == "__main__":
    main()
