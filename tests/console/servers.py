"""A real console server (``sgdt serve`` on a loopback port) for the console's tests: its fixtures
are imported by the test modules that use them."""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
# as root in a closed network: no sandbox, and none of chromium's own connections
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


@dataclass
class Server:
    proc: subprocess.Popen
    url: str  # the printed address, token included
    base: str  # http://host:port
    token: str

    def headers(self) -> dict:
        return {"X-Sgdt-Token": self.token}

    def stop(self, sig=signal.SIGINT, timeout: float = 30) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def start_server(*args: str, timeout: float = 60) -> Server:
    exe = Path(sys.executable).parent / "sgdt"
    proc = subprocess.Popen([str(exe), "serve", "--port", "0", "--no-preload", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline, line = time.monotonic() + timeout, ""
    while time.monotonic() < deadline and proc.poll() is None:
        ready, _, _ = select.select([proc.stdout], [], [], 0.5)
        if ready:
            line = proc.stdout.readline().decode()
            if "token=" in line:
                break
    match = re.search(r"(http://[^/\s]+)/\?token=(\S+)", line)
    if match is None:
        proc.kill()
        raise RuntimeError(f"the console did not start: {line!r} "
                           f"{proc.stderr.read().decode() if proc.poll() is not None else ''}")
    return Server(proc, match.group(0), match.group(1), match.group(2))


@pytest.fixture
def server():
    srv = start_server()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def module_server():
    srv = start_server()
    yield srv
    srv.stop()
