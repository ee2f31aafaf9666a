"""``imutwin serve`` in a subprocess on 127.0.0.1 (a free port), for the tests whose client
must not share the server's process: a server that wedges its event loop (or spins while
holding the GIL) would take an in-process client down with it, and signals (SIGTERM) need a
process of their own.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

STARTUP_S = 30.0  # a cold start imports numpy, scipy and the app: seconds on a busy machine
ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    """User + system CPU time the process has used (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class Served:
    proc: subprocess.Popen[bytes]
    port: int
    log_path: Path

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def ws(self, path: str) -> str:
        return f"ws://127.0.0.1:{self.port}{path}"

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def healthz_s(self, timeout_s: float) -> float:
        """Seconds /healthz took to answer 200 (raises httpx.TimeoutException past ``timeout_s``)."""
        t = time.monotonic()
        r = httpx.get(f"{self.http}/healthz", timeout=timeout_s)
        assert r.status_code == 200
        return time.monotonic() - t

    def terminate(self, within_s: float) -> float:
        """SIGTERM; seconds until the process exited (fails past ``within_s``)."""
        t = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=within_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"imutwin serve did not exit within {within_s} s of SIGTERM:\n{self.log()[-3000:]}")
        return time.monotonic() - t


@contextmanager
def served(tmp_path: Path, env: dict[str, str] | None = None, args: tuple[str, ...] = ()) -> Iterator[Served]:
    """``python -m service.cli serve`` with ``IMUTWIN_*`` from ``env``; killed at the end if
    still running."""
    port = free_port()
    log_path = tmp_path / f"serve-{port}.log"
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), "IMUTWIN_LOG_LEVEL": "warning", **(env or {})}
    with log_path.open("wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(port), *args],
                                env=full_env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    s = Served(proc, port, log_path)
    try:
        deadline = time.monotonic() + STARTUP_S
        while True:
            try:
                if httpx.get(f"{s.http}/readyz", timeout=1.0).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"imutwin serve did not become ready in {STARTUP_S} s:\n{s.log()}")
            time.sleep(0.1)
        yield s
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
