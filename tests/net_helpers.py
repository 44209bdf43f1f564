"""Helpers the tests against links share: a fresh ``memory://`` URL (the in-process link of
tests that need no socket), a free UDP port (those where the socket is the point), waiting on a
condition."""

from __future__ import annotations

import itertools
import socket
import subprocess
import time
from collections.abc import Callable

_MEMORY_LINKS = itertools.count()


def memory_url(what: str) -> str:
    """A ``memory://`` URL no other link of this process uses: the first
    :func:`~hitl_bridge.mavlink.transport.open_transport` of it makes the pair, the second
    takes the other end."""
    return f"memory://{what}-{next(_MEMORY_LINKS)}"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(what: str, cond: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> None:
    """Poll ``cond`` until true; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out waiting for {what}")


def reap(*procs: subprocess.Popen[str] | subprocess.Popen[bytes] | None) -> None:
    """Kill and wait for each process still running (None: never started); the ``finally`` of
    a test that started processes, so none outlives it."""
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def read_port(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> int:
    """The port ``hitl-bridge sitl`` prints ("... (port N) ...") on its stdout."""
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "(port " in line:
            return int(line.split("(port ")[1].split(")")[0])
        if not line and proc.poll() is not None:
            break
    raise AssertionError("sitl did not print its port")
