"""Which runtime runs the network (no heavy imports: the CLI's options read it at start-up)."""

from __future__ import annotations

RUNTIMES = ("auto", "onnx", "torch")
DEFAULT_RUNTIME = "auto"  # ONNX Runtime when installed and the export works, else PyTorch


def check_runtime(runtime: str) -> str:
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime
