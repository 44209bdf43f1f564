"""A cold numba cache compiled on both cores (issue 13, item 3).

On a cache that holds no compiled kernel of this tree yet (a fresh clone, an upgrade), the
first in-process run compiles about 42 s of kernels on a 2-core machine before it flies at
speed: the plant's (physics, wind, battery, sensors, the bridge's HIL encoders; about 16 s;
22 s with the link's reader, framer and channel map) and the stand-in autopilot's
(estimator, guidance, attitude laws, allocation; about 22 s).
They do not depend on each other, so :func:`start` compiles the plant's in a second process
(``python -m hitl_bridge.experiments.precompile``: :func:`~hitl_bridge.bridge.sitl_run.
warm_up_plant` on a plant of the default configuration, then a few lockstep ticks of a bridge
answered by the stand-in's packer; numba compiles by type, not by value, so its machine code
is the one any configuration uses) while this process compiles
the autopilot's (:func:`~hitl_bridge.standin.autopilot_peer.warm_up`); :func:`finish` waits
for it, and the run then loads the plant's kernels from the cache. numba writes its cache
files by a rename, so two processes compiling into one cache do not corrupt it; a kernel
both compile is compiled twice, no more. A warm cache, or a second process that fails, costs
nothing but what the run would have compiled itself.
"""

from __future__ import annotations

import contextlib
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

#: what :func:`finish` waits at most for the second process (then the run compiles itself;
#: the second process takes about 22 s on the 2-core development machine)
TIMEOUT_S = 120.0
#: the file in the cache directory that says a second process is compiling into it: a run
#: that finds it (younger than :data:`TIMEOUT_S`) compiles on its own, so that parallel runs
#: on a cold cache (a campaign's workers, pytest-xdist) start one second process, not one each
LOCK = "precompile.lock"


def cache_is_cold() -> bool:
    """True if numba's cache directory (``NUMBA_CACHE_DIR``, which ``hitl_bridge`` sets on
    import) holds no compiled plant kernel: the first run of this tree."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache:
        return False  # numba's default, beside the sources: not ours to judge
    return next(Path(cache).rglob("plant.*.nbi"), None) is None


def _take_lock(cache: Path) -> bool:
    """Create :data:`LOCK` (True), unless another run holds it; a lock older than
    :data:`TIMEOUT_S` is a dead run's and is taken over."""
    lock = cache / LOCK
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                if time.time() - lock.stat().st_mtime < TIMEOUT_S:
                    return False
                lock.unlink()
            except FileNotFoundError:
                pass
            continue
        except OSError:
            return False
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        return True
    return False


def start() -> subprocess.Popen[bytes] | None:
    """On a cold cache, on a machine of two cores or more, start compiling the plant's
    kernels in a second process; None on a warm cache, one core, while another run's second
    process compiles (:data:`LOCK`), or if the process cannot start."""
    if (os.cpu_count() or 1) < 2 or not cache_is_cold():
        return None
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not _take_lock(cache):
        return None
    try:
        proc = subprocess.Popen([sys.executable, "-m", "hitl_bridge.experiments.precompile"],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError as exc:
        _release(cache)
        log.info("precompile: no second process (%s): compiling in this one", exc)
        return None
    print("numba cache cold: compiling the plant's kernels in a second process, the "
          "autopilot's in this one (once per source tree)", file=sys.stderr, flush=True)
    return proc


def _release(cache: Path) -> None:
    with contextlib.suppress(OSError):
        (cache / LOCK).unlink()


def stop(proc: subprocess.Popen[bytes] | None) -> None:
    """End :func:`start`'s process now (the run failed or was interrupted)."""
    if proc is None:
        return
    if proc.poll() is None:
        proc.kill()
    proc.wait()
    _release(Path(os.environ.get("NUMBA_CACHE_DIR", ".")))


def finish(proc: subprocess.Popen[bytes] | None, timeout_s: float = TIMEOUT_S) -> None:
    """Wait for :func:`start`'s process (None: nothing to wait for). One that fails or
    outlives ``timeout_s`` is ended; the run compiles what it did not."""
    if proc is None:
        return
    t0 = time.monotonic()
    try:
        rc = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        stop(proc)
        log.warning("precompile: the second process took over %.0f s; ended", timeout_s)
        return
    except BaseException:
        stop(proc)
        raise
    _release(Path(os.environ.get("NUMBA_CACHE_DIR", ".")))
    if rc != 0:
        log.warning("precompile: the second process failed (exit %d); the run compiles "
                    "the plant's kernels itself", rc)
    else:
        log.info("precompile: the plant's kernels compiled (waited %.1f s)",
                 time.monotonic() - t0)


def _compile_plant() -> None:
    """The plant's kernels, then the link's: a bridge over an in-process pair answered by
    the stand-in's own answer packer for a few ticks (its reader, channel map, framer)."""
    import numpy as np
    from pymavlink.dialects.v20 import common as mavlink2

    from hitl_bridge.bridge.lockstep import SimBridge
    from hitl_bridge.bridge.sitl_run import warm_up_plant
    from hitl_bridge.experiments.loopback import build_plant
    from hitl_bridge.mavlink.hil import HIL_SENSOR, hil_actuator_controls_frame
    from hitl_bridge.mavlink.mav import Framer
    from hitl_bridge.mavlink.transport import memory_pair

    plant = build_plant()
    warm_up_plant(plant)
    a, b = memory_pair("precompile", threaded=False)
    bridge = SimBridge(plant, a, status_interval_s=1e9, prelock_speed=0)
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = np.zeros(128, dtype=np.uint8)
    controls = np.full(16, 0.1)
    bridge.service(0.0)
    b.send(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3).pack(mav))  # the hello
    framer = Framer()
    for seq in range(20):
        bridge.service(0.0)
        for f in framer.feed(b.recv(0.0)):
            if f.msg_id == HIL_SENSOR.id:  # answered disarmed, then armed
                end = hil_actuator_controls_frame(int(f.unpack()[0]), controls, seq > 10, buf,
                                                  0, seq, 1, 1)
                b.send(buf[:end].tobytes())
    steps = bridge.counters.steps
    bridge.close()
    if steps < 15:  # the link's kernels were not all reached: say so (exit 1)
        raise RuntimeError(f"precompile: the bridge stepped {steps} times of 19")

if __name__ == "__main__":
    _compile_plant()
