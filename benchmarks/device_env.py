"""What the device check runs on: Python, torch (CUDA build, GPU, bf16, NCCL), onnxruntime providers.

Usage: ``python benchmarks/device_env.py OUT.json`` (benchmarks/device_check.sh calls it); prints the
same JSON. Exits 1 when torch is missing or older than 2.11, the floor the project declares.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

TORCH_FLOOR = (2, 11)


def describe() -> dict[str, object]:
    info: dict[str, object] = {"python": platform.python_version(), "executable": sys.executable,
                               "cpus": os.cpu_count()}
    try:
        import torch
    except ImportError as exc:
        info["torch"] = f"missing: {exc}"
        info["torch_ok"] = False
        return info
    version = tuple(int(p) for p in torch.__version__.split("+")[0].split(".")[:2])
    info.update(torch=torch.__version__, torch_ok=version >= TORCH_FLOOR, torch_cuda=torch.version.cuda,
                cuda_available=torch.cuda.is_available())
    if torch.cuda.is_available():
        props = torch.cuda.get_device_properties(0)
        info.update(gpu=props.name, gpu_count=torch.cuda.device_count(), capability=f"{props.major}.{props.minor}",
                    gpu_memory_gb=round(props.total_memory / 2**30, 1), bf16=torch.cuda.is_bf16_supported(),
                    cudnn=torch.backends.cudnn.version())
    import torch.distributed as dist

    info["nccl"] = dist.is_available() and dist.is_nccl_available()
    try:
        import onnxruntime as ort

        info.update(onnxruntime=ort.__version__, ort_providers=ort.get_available_providers())
    except ImportError as exc:
        info["onnxruntime"] = f"missing: {exc}"
    try:
        import superflow

        info["superflow"] = f"{superflow.__version__} from {Path(superflow.__file__).parent.parent}"
    except ImportError as exc:
        info["superflow"] = f"missing: {exc}"
    return info


def main() -> None:
    info = describe()
    text = json.dumps(info, indent=2)
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(text + "\n")
    print(text)
    sys.exit(0 if info.get("torch_ok") else 1)


if __name__ == "__main__":
    main()
