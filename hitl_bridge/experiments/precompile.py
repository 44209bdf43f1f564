"""A cold numba cache compiled on both cores (issue 13, item 3).

On a cache that holds no compiled kernel of this tree yet (a fresh clone, an upgrade), the
first in-process run compiles about 40 s of kernels on a 2-core machine before it flies at
speed: the plant's (physics, wind, battery, sensors, the bridge's HIL encoders; about 16 s)
and the stand-in autopilot's (estimator, guidance, attitude laws, allocation; about 22 s).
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

import logging
import os
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

#: what :func:`finish` waits at most for the second process (then the run compiles itself)
TIMEOUT_S = 180.0


def cache_is_cold() -> bool:
    """True if numba's cache directory (``NUMBA_CACHE_DIR``, which ``hitl_bridge`` sets on
    import) holds no compiled plant kernel: the first run of this tree."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache:
        return False  # numba's default, beside the sources: not ours to judge
    return next(Path(cache).rglob("plant.*.nbi"), None) is None


def start() -> subprocess.Popen[bytes] | None:
    """On a cold cache, start compiling the plant's kernels in a second process; None on a
    warm one (or if the process cannot start)."""
    if not cache_is_cold():
        return None
    try:
        proc = subprocess.Popen([sys.executable, "-m", "hitl_bridge.experiments.precompile"],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    except OSError as exc:
        log.info("precompile: no second process (%s): compiling in this one", exc)
        return None
    print("numba cache cold: compiling the plant's kernels in a second process, the "
          "autopilot's in this one (once per source tree)", file=sys.stderr, flush=True)
    return proc


def finish(proc: subprocess.Popen[bytes] | None, timeout_s: float = TIMEOUT_S) -> None:
    """Wait for :func:`start`'s process (None: nothing to wait for). One that fails or
    outlives ``timeout_s`` is ended; the run compiles what it did not."""
    if proc is None:
        return
    t0 = time.monotonic()
    try:
        rc = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        log.warning("precompile: the second process took over %.0f s; ended", timeout_s)
        return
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
    buf = np.zeros(128, dtype=np.uint8)
    controls = np.zeros(16)
    bridge.service(0.0)
    framer = Framer()
    for seq in range(20):
        bridge.service(0.0)
        for f in framer.feed(b.recv(0.0)):
            if f.msg_id == HIL_SENSOR.id:
                end = hil_actuator_controls_frame(int(f.unpack()[0]), controls, seq > 10, buf,
                                                  0, seq, 1, 1)
                b.send(buf[:end].tobytes())
    bridge.close()


if __name__ == "__main__":
    _compile_plant()
