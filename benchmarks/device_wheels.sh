#!/usr/bin/env bash
# Download, here, the wheels a bare CUDA machine may lack for `benchmarks/device_check.sh`, for
# manylinux x86-64 and CPython 3.12 (pure-Python ones are py3-none-any), into a folder that travels
# with the tree (default .whl/, git-ignored). The machine is assumed to bring its own CUDA PyTorch
# (>= 2.11) and numpy, pyarrow, onnxruntime, opencv, scikit-image, transformers; device_check.sh
# installs from here only what it finds missing. Versions are those the CPU suite runs with.
#
# Usage: bash benchmarks/device_wheels.sh [DEST] [PYTHON_VERSION]     (defaults: .whl 3.12)
set -euo pipefail
DEST=${1:-.whl}
PYVER=${2:-3.12}
PYTHON=${PYTHON:-python3}

WHEELS=(
    # the package's own needs (pyproject.toml dependencies, less torch/numpy/pyarrow/opencv/skimage/onnxruntime)
    zarr==3.1.6 numcodecs==0.16.6 donfig==0.8.1.post1 google-crc32c==1.9.1
    dask==2026.11.0 distributed==2026.11.0 cloudpickle==3.1.3 fsspec==2026.9.0 toolz==1.2.0 partd==1.4.2
    locket==1.0.0 pandas==3.1.2 python-dateutil==4.0.0 tzdata==2026.6
    msgpack==1.2.4 psutil==7.2.2 sortedcontainers==2.4.0 tblib==3.2.2 tornado==6.6.2 zict==3.0.0
    jinja2==3.1.6 markupsafe==3.0.4
    click==8.5.1 pyyaml==6.0.5 tqdm==4.70.2 packaging==26.4 typing-extensions==4.16.0
    # the check itself: pytest, onnx (the CUDA tests export tiny ONNX models), a build backend for
    # `pip install --no-deps .` without an index
    pytest==9.2.0 iniconfig==2.3.1 pluggy==1.7.0 pygments==2.21.0
    onnx==1.23.2 ml-dtypes==0.7.0 protobuf==7.37.0
    setuptools==80.9.0 wheel==0.45.1
)

mkdir -p "$DEST"
"$PYTHON" -m pip download --quiet --no-deps --only-binary=:all: --python-version "$PYVER" --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
    --platform any -d "$DEST" "${WHEELS[@]}"
count=$(find "$DEST" -maxdepth 1 -name '*.whl' | wc -l)
echo "device_wheels: $count wheels in $DEST, $(du -sh "$DEST" | cut -f1) in all (limit: 64 MiB with everything carried)"
