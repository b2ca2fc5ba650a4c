"""Where kgn-viz writes, listens and computes on this machine (no heavy imports: the CLI reads it at start-up).

- ``recordings_dir()``: ``recordings/`` under the current working directory, never inside the
  installed package (a site-packages folder is no place for user data); started from the
  repository's root, as the README does, it is the repository's own ``recordings/``.
  ``KGN_VIZ_RECORDINGS`` overrides it. Read at call time, so it follows the working directory.
- ``free_port()``: a free TCP port on the loopback interface (servers, viewers and tests pick one this way).
- ``models_dir()``: ``models/`` under the current working directory (``KGN_VIZ_MODELS`` overrides it):
  the checkpoints the app offers beside the shipped one (the official ``kgnv1.pth`` / ``kgnv2.pth``).
- ``RUNTIMES``: which runtime runs the network.
- ``REPO_ROOT``: the repository the package runs from (its ``assets/`` and example ``recordings/``).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]  # the repository: assets/ (checkpoint, demo frames), recordings/
RECORDINGS_ENV = "KGN_VIZ_RECORDINGS"
DEFAULT_CHECKPOINT = REPO_ROOT / "assets" / "kgn.pt"  # the shipped network
MODELS_ENV = "KGN_VIZ_MODELS"
MODEL_SUFFIXES = (".pt", ".pth")
RUNTIMES = ("auto", "int8", "onnx", "torch")
# auto: ONNX Runtime in int8 for the shipped weights (their int8 graph ships in assets/), in float32 for
# any other checkpoint; PyTorch when ONNX Runtime is missing or rejects the export
DEFAULT_RUNTIME = "auto"


def recordings_dir() -> Path:
    env = os.environ.get(RECORDINGS_ENV)
    return Path(env).expanduser() if env else Path.cwd() / "recordings"


def models_dir() -> Path:
    env = os.environ.get(MODELS_ENV)
    return Path(env).expanduser() if env else Path.cwd() / "models"


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def check_runtime(runtime: str) -> str:
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    return runtime
