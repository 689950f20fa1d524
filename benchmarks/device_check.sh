#!/usr/bin/env bash
# The GPU device check: from a fresh clone plus the wheel folder of benchmarks/device_wheels.sh, on a
# bare CUDA machine with its own PyTorch (>= 2.11), in under 8 minutes on one H100:
#
#   1. a virtual environment that sees the machine's packages (its CUDA torch stays), the wheels it
#      lacks installed from the wheel folder (--no-index --no-deps), the project with --no-deps -e;
#   2. `pytest -m cuda` (tests/cuda);
#   3. a pretraining step (MinkUNet-34, batch 4, 2 sweeps, nuScenes-sized synthetic semantic shards)
#      without and with AMP: steps/s, data-wait share, peak GPU memory;
#   4. the sparse convolution against dense conv3d on the GPU;
#   5. peak GPU memory by sweep count (1, 2, 5, 7) beside the paper's 5.7 / 5.9 / 6.3 / 7.0 GB;
#
# then OUT_DIR/summary.md (printed) and summary.json, with every phase's status; the full output is in
# OUT_DIR/device_check.log. Every phase runs under `timeout` inside one overall budget, so one hang
# costs its phase only. --cpu-dry-run runs the same phases on a CPU with tiny sizes (the suite does,
# tests/benchmarks/test_device_check.py); SUPERFLOW_CUDA_TESTS_ON=cpu then also runs the CUDA tests'
# logic on the CPU instead of skipping them.
#
# Usage: bash benchmarks/device_check.sh [--cpu-dry-run] [--wheels DIR] [--budget SECONDS] OUT_DIR
#        PYTHON=/path/to/python: the interpreter whose torch is used (default: the clone's .venv/bin/python
#        when there is one, as `make install` makes it, else python3: a bare GPU machine's own).
set -uo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [[ -z "${PYTHON:-}" ]]; then
    if [[ -x "$REPO/.venv/bin/python" ]]; then PYTHON="$REPO/.venv/bin/python"; else PYTHON=python3; fi
fi
DRY=0
WHEELS="$REPO/.whl"
BUDGET=""
OUT=""
while (($#)); do
    case "$1" in
        --cpu-dry-run) DRY=1 ;;
        --wheels) WHEELS=$2; shift ;;
        --budget) BUDGET=$2; shift ;;
        -h|--help) sed -n '2,22p' "${BASH_SOURCE[0]}"; exit 0 ;;
        -*) echo "device_check: unknown option $1 (see --help)" >&2; exit 2 ;;
        *) OUT=$1 ;;
    esac
    shift
done
if [[ -z "$OUT" ]]; then
    echo "usage: bash benchmarks/device_check.sh [--cpu-dry-run] [--wheels DIR] [--budget SECONDS] OUT_DIR" >&2
    exit 2
fi
mkdir -p "$OUT" && OUT=$(cd "$OUT" && pwd)
[[ -d "$WHEELS" ]] && WHEELS=$(cd "$WHEELS" && pwd)
rm -rf "$OUT/phases" "$OUT/results" "$OUT/work"
mkdir -p "$OUT/phases" "$OUT/results" "$OUT/work"
LOG="$OUT/device_check.log"
: > "$LOG"
WORK="$OUT/work"
VENV="$WORK/venv"
VPY="$VENV/bin/python"

if ((DRY)); then   # tiny sizes: the point is that every phase runs, not the figures
    BUDGET=${BUDGET:-420}; DEVICE=cpu; BACKBONE=minkunet18; WIDTH=0.125; POINTS=300; SAMPLES=8
    BATCH=2; STEPS=1; WARMUP=0; WORKERS=0; THREADS=1; SWEEPS="1"
    SPARSE_ARGS=(--voxels 2000 --channels 8 --repeats 2 --azimuths 512)
else
    BUDGET=${BUDGET:-450}; DEVICE=cuda; BACKBONE=minkunet34; WIDTH=1.0; POINTS=34000; SAMPLES=48
    BATCH=4; STEPS=10; WARMUP=2; WORKERS=4; THREADS=4; SWEEPS="1 2 5 7"
    SPARSE_ARGS=(--voxels 30000 --channels 32 --repeats 10)
fi
START=$SECONDS
DEADLINE=$((START + BUDGET))
NPHASE=0

record() {  # record NAME STATUS SECONDS LIMIT NOTE
    NPHASE=$((NPHASE + 1))
    local note=${5//\"/\'}
    printf '{"name": "%s", "status": "%s", "seconds": %s, "limit": %s, "note": "%s"}\n' \
        "$1" "$2" "$3" "$4" "$note" > "$OUT/phases/$(printf %02d "$NPHASE")-$1.json"
}

phase() {  # phase NAME LIMIT_SECONDS COMMAND...: run it time-boxed, log it, record its status
    local name=$1 limit=$2
    shift 2
    local left=$((DEADLINE - SECONDS))
    if ((left < 15)); then
        record "$name" skipped 0 "$limit" "the overall budget is spent"
        return 1
    fi
    ((limit > left)) && limit=$left
    echo "=== $(date -u +%H:%M:%S) phase $name (limit ${limit} s): $*" >> "$LOG"
    local t0=$SECONDS rc
    timeout -k 10 "$limit" "$@" >> "$LOG" 2>&1
    rc=$?
    local took=$((SECONDS - t0)) status=ok
    if ((rc == 124 || rc == 137)); then status=timeout; elif ((rc != 0)); then status="failed (exit $rc)"; fi
    echo "=== phase $name: $status in ${took} s" >> "$LOG"
    record "$name" "$status" "$took" "$limit" ""
    return $rc
}

skip() {  # skip NAME WHY
    record "$1" skipped 0 0 "$2"
    echo "=== phase $1: skipped, $2" >> "$LOG"
}

commit=$(git -C "$REPO" rev-parse --short HEAD 2>/dev/null || echo unknown)
printf '{"dry_run": %s, "commit": "%s", "started": "%s", "budget_s": %s, "device": "%s", "python": "%s"}\n' \
    "$([[ $DRY == 1 ]] && echo true || echo false)" "$commit" "$(date -u +%FT%TZ)" "$BUDGET" "$DEVICE" "$PYTHON" \
    > "$OUT/meta.json"

# 1. Environment: a venv whose site-packages come first, then the machine's own (a .pth calling
# site.addsitedir, like --system-site-packages, but also when PYTHON is itself a venv or conda python).
make_venv() {
    "$PYTHON" -m venv --without-pip "$VENV" || return 1
    local site machine
    site=$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') || return 1
    machine=$("$PYTHON" -c 'import site, sys; print(repr([p for p in site.getsitepackages() + [site.getusersitepackages()]]))') || return 1
    printf 'import site; list(map(site.addsitedir, %s))\n' "$machine" > "$site/zz_machine_site.pth"
    "$VPY" -m pip --version
}
missing_wheels() {  # the wheel files whose distribution the venv cannot import yet
    "$VPY" - "$WHEELS" <<'PY'
import importlib.metadata as md, pathlib, re, sys
for wheel in sorted(pathlib.Path(sys.argv[1]).glob("*.whl")):
    name = re.sub(r"[-_.]+", "-", wheel.name.split("-")[0]).lower()
    try:
        print(f"have {name} {md.version(name)}", file=sys.stderr)
    except md.PackageNotFoundError:
        print(wheel)
PY
}
install_wheels() {
    local files
    files=$(missing_wheels) || return 1
    if [[ -z "$files" ]]; then echo "nothing to install"; return 0; fi
    # shellcheck disable=SC2086
    "$VPY" -m pip install --no-index --no-deps --disable-pip-version-check $files
}
install_project() {
    local pip=("$VPY" -m pip install --no-deps --disable-pip-version-check)
    if compgen -G "$WHEELS/setuptools-*.whl" > /dev/null; then  # offline: the build backend from the wheel folder
        "${pip[@]}" --no-index --find-links "$WHEELS" -e "$REPO"
    elif "$VPY" -c 'import setuptools, wheel' 2> /dev/null; then  # the machine's own build backend
        "${pip[@]}" --no-build-isolation -e "$REPO"
    else
        echo "no setuptools wheel in $WHEELS and no setuptools + wheel here: the build backend comes from the index"
        "${pip[@]}" -e "$REPO"
    fi
}

export PYTHON VENV VPY WHEELS REPO
export -f make_venv missing_wheels install_wheels install_project

if ! phase venv 60 bash -c make_venv; then
    # No venv module (or a broken one): install into the machine's python itself; it is a lent machine.
    VPY=$PYTHON
    export VPY PIP_BREAK_SYSTEM_PACKAGES=1
    echo "=== no venv: installing into $PYTHON itself" >> "$LOG"
fi
if [[ -d "$WHEELS" ]] && compgen -G "$WHEELS/*.whl" > /dev/null; then
    phase wheels 90 bash -c install_wheels
else
    skip wheels "no wheel folder at $WHEELS (benchmarks/device_wheels.sh makes one); using what the machine has"
fi
phase project 90 bash -c install_project
phase env 60 "$VPY" "$REPO/benchmarks/device_env.py" "$OUT/results/env.json"

cd "$REPO" || exit 1
export OMP_NUM_THREADS=$THREADS PYTHONDONTWRITEBYTECODE=1

# 2. The CUDA tests (skipped on a CPU unless SUPERFLOW_CUDA_TESTS_ON=cpu).
phase pytest-cuda 200 "$VPY" -m pytest -m cuda tests/cuda -q -rs -p no:cacheprovider \
    --junitxml="$OUT/pytest-cuda.xml"

# 3-5. Figures: the synthetic shards once, then each benchmark reads them.
DATA="$WORK/shards"
BENCH=(--backbone "$BACKBONE" --width-scale "$WIDTH" --device "$DEVICE" --threads "$THREADS" --data "$DATA")
if phase data 120 "$VPY" benchmarks/bench_train_step.py data --data "$DATA" --samples "$SAMPLES" --points "$POINTS"; then
    STEP=(benchmarks/bench_train_step.py step "${BENCH[@]}" --batch "$BATCH" --steps "$STEPS" --warmup "$WARMUP"
          --workers "$WORKERS" --dense-sweeps 2)
    phase step-fp32 120 "$VPY" "${STEP[@]}" --amp off --json "$OUT/results/step_fp32.json"
    phase step-amp 120 "$VPY" "${STEP[@]}" --amp auto --json "$OUT/results/step_amp.json"
else
    skip step-fp32 "no synthetic data"
    skip step-amp "no synthetic data"
fi
phase sparse-conv 60 "$VPY" benchmarks/bench_sparse_conv.py --device "$DEVICE" --threads "$THREADS" "${SPARSE_ARGS[@]}" \
    --json "$OUT/results/sparse_conv.json"
if [[ -d "$DATA" ]]; then
    # shellcheck disable=SC2086
    phase memory 150 "$VPY" benchmarks/bench_train_step.py memory "${BENCH[@]}" --sweeps $SWEEPS --child-timeout 60 \
        --json "$OUT/results/memory.json"
else
    skip memory "no synthetic data"
fi

# Summary: standard library only, with the machine's python, whatever failed above.
elapsed=$((SECONDS - START))
"$PYTHON" - "$OUT/meta.json" "$elapsed" <<'PY'
import json, sys
meta = json.load(open(sys.argv[1])); meta["elapsed_s"] = int(sys.argv[2]); json.dump(meta, open(sys.argv[1], "w"))
PY
rm -rf "$DATA"
"$PYTHON" "$REPO/benchmarks/device_summary.py" "$OUT" | tee -a "$LOG"
