"""The floor of the present link design (issue 13, item 1): the RW hover loopback through the
four compiled link calls a tick makes (the simulator's truth + sensor packing, the stand-in's
read, its HIL_ACTUATOR_CONTROLS packing, the simulator's read), the same bytes, with none of
the services' bookkeeping (schedulers, counters, transport, tlog, hash, GPS and battery
frames), against the same loop without the codec, interleaved, the best of each.

What this reaches is what a link whose bookkeeping costs nothing would reach with these four
calls; what ``hitl-bridge bench``'s ``loopback_codec_ratio`` reaches is the real link. The
difference is the services' Python per tick. Not a product path: it skips what a link must
count and check.

    .venv/bin/python scripts/loopback_kernels_only.py [--seconds 5] [--repeats 8]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hitl_bridge.bridge.lockstep import load_channel_map, reset_on_ground  # noqa: E402
from hitl_bridge.experiments.loopback import (  # noqa: E402
    build_autopilot,
    build_plant,
    run_loopback,
)
from hitl_bridge.mavlink.hil import (  # noqa: E402
    HilSensorDecoder,
    HilSensorEncoder,
    hil_actuator_controls_frame,
    read_actuator_kernel,
)
from hitl_bridge.mavlink.wire import CRC_EXTRA, N_META  # noqa: E402
from hitl_bridge.standin import autopilot_peer as peer_mod  # noqa: E402


def kernels_only(plant, autopilot, seconds: float) -> float:  # type: ignore[no-untyped-def]
    """Microseconds per step of the loop through the four link calls alone."""
    P = peer_mod
    home = (plant.sim.home.lat_deg, plant.sim.home.lon_deg, plant.sim.home.alt_msl_m)
    channel_map = load_channel_map(plant)
    encoder = HilSensorEncoder(0)
    tx = np.zeros(4096, np.uint8)
    tx2 = np.zeros(256, np.uint8)
    fbuf = np.zeros(P._N_F)
    fbuf[P._F_HOME:P._F_HOME + 3] = home
    ibuf = np.zeros(P._N_I, np.int64)
    ibuf[P._I_GAP], ibuf[P._I_MIN_ALT], ibuf[P._I_MAX_ALT] = (
        P.MAX_SENSOR_GAP_US, P.MIN_ALT_MM, P.MAX_ALT_MM)
    truth_decoder = P.TruthDecoder(home, fbuf[P._F_TRUTH:P._F_TRUTH + P._N_TRUTH])
    sensor_decoder = HilSensorDecoder(fbuf[P._F_SENSOR:P._F_SENSOR + P.N_SENSOR_FLOATS])
    meta = np.zeros((64, N_META), np.int64)
    scratch = np.zeros(P._SCRATCH_LEN, np.uint8)
    meta1 = np.zeros((1, N_META), np.int64)
    payload = np.zeros(81, np.uint8)
    controls_in = np.empty(16)
    reset_on_ground(plant)
    autopilot.reset()
    channel_map.reset()
    n = round(seconds * 1e6) // plant.dt_us
    seq = 0
    t0 = time.perf_counter()
    for _ in range(n):
        frame = plant.sample_sensors()
        t = plant.time_us
        ends = encoder.frames_into(frame, tx, 0, seq, 1, 51, plant.truth_snapshot(), t)
        assert ends is not None
        ibuf[P._I_LAST] = max(0, t - plant.dt_us)
        if P._peer_read_ws(tx[:ends[1]].tobytes(), CRC_EXTRA, meta, scratch, fbuf, ibuf) < 0:
            raise RuntimeError("the stand-in's read refused the simulator's tick")
        row = ibuf.tolist()
        lat, lon, alt, tas, ias = fbuf[P._F_TRUTH_OUT:P._F_TRUTH_OUT + 5].tolist()
        truth = truth_decoder.fill(row[P._I_STATE_T], lat, lon, alt, tas, ias)
        sensed = sensor_decoder.fill(row[P._I_T], row[P._I_FLAGS])
        sensed.gps = frame.gps  # (not framed here: the GPS sample itself)
        autopilot.step(row[P._I_T], sensed, truth)
        armed = autopilot.armed
        controls = autopilot.controls() if armed else np.zeros(16)
        end = hil_actuator_controls_frame(row[P._I_T], controls, armed, tx2, 0, seq, 1, 1)
        ok, _, _, mode = read_actuator_kernel(tx2[:end].tobytes(), CRC_EXTRA, meta1, payload,
                                              controls_in)
        plant.step(channel_map.decode_actuators(controls_in, bool(mode & 128)))
        seq = (seq + 2) & 0xFF
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap_.add_argument("--seconds", type=float, default=5.0)
    ap_.add_argument("--repeats", type=int, default=8)
    ap_.add_argument("--estimator", choices=("ideal", "sensors"), default="ideal")
    args = ap_.parse_args()
    logging.disable(logging.INFO)
    plant = build_plant(seed=1)
    autopilot = build_autopilot(hover_alt_m=5.0, estimator=args.estimator)
    run_loopback(plant, autopilot, 1.0)
    run_loopback(plant, autopilot, 1.0, codec=False)
    kernels_only(plant, autopilot, 1.0)
    best = {"kernels only": float("inf"), "link": float("inf"), "no codec": float("inf")}
    for _ in range(args.repeats):
        best["kernels only"] = min(best["kernels only"],
                                   kernels_only(plant, autopilot, args.seconds))
        for key, codec in (("link", True), ("no codec", False)):
            r = run_loopback(plant, autopilot, args.seconds, codec=codec)
            best[key] = min(best[key], r.wall_time_s / r.steps * 1e6)
    print(f"RW hover, {args.estimator} estimator, {args.seconds:g} s of sim, best of "
          f"{args.repeats}, us per step (ratio = no codec / this):")
    for key, us in best.items():
        print(f"  {key:13s} {us:6.1f}   {best['no codec'] / us:.3f}")


if __name__ == "__main__":
    main()
