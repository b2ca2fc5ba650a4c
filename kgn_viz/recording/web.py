"""Rerun's web viewer on a chosen interface (loopback by default), stoppable.

rerun 0.41's Python ``rr.serve_web_viewer`` has no bind option (it listens on 0.0.0.0) and no
way to stop it. The ``rerun`` binary that ships with rerun-sdk (package ``rerun_cli``) takes
``--bind``; run as ``rerun --serve-web --bind HOST --web-viewer-port P GRPC_URL`` it hosts only
the viewer's HTML/JS/Wasm, pointed at our own gRPC server (``rr.GrpcServerSink``, bound the
same way), and stops with its child process.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import quote

import rerun_cli

from kgn_viz.settings import free_port

START_TIMEOUT_S = 20.0


def rerun_binary() -> Path:
    """The ``rerun`` executable bundled with rerun-sdk (``RERUN_CLI_PATH`` overrides, as in rerun_cli)."""
    if "RERUN_CLI_PATH" in os.environ:
        return Path(os.environ["RERUN_CLI_PATH"])
    return Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")


class WebViewer:
    """One rerun web viewer process serving ``grpc_url``'s stream on ``host:port``."""

    def __init__(self, grpc_url: str, host: str = "127.0.0.1", port: int | None = None) -> None:
        self.grpc_url = grpc_url
        self.host = host
        self.port = port or free_port()
        self._proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{shown}:{self.port}/?url={quote(self.grpc_url, safe='')}"

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> "WebViewer":
        if self.running:
            return self
        cmd = [str(rerun_binary()), "--serve-web", "--bind", self.host, "--web-viewer-port", str(self.port),
               self.grpc_url]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT_S
        probe = "127.0.0.1" if self.host in ("0.0.0.0", "::") else self.host
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise RuntimeError(f"rerun web viewer exited with code {self._proc.returncode} ({' '.join(cmd)})")
            try:
                with socket.create_connection((probe, self.port), timeout=0.5):
                    return self
            except OSError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"rerun web viewer did not start listening on {self.host}:{self.port} "
                           f"within {START_TIMEOUT_S:.0f} s")

    def stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None
