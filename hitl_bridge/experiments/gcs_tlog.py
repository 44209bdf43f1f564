"""The ground-station telemetry of a stand-in run, written into its link.tlog.

A tlog of the HIL link alone holds HIL_SENSOR, HIL_GPS and HIL_ACTUATOR_CONTROLS: a ground
station replaying it (QGroundControl's "Replay flight data", MAVExplorer) finds no vehicle.
:class:`GcsTelemetryTap` adds what a ground station connected to the stand-in would have
received: the stand-in's own ground-station server
(:class:`~hitl_bridge.standin.standin_gcs.StandInGcs`, the same messages, fields and rates as
on QGroundControl's link: HEARTBEAT, SYS_STATUS, ATTITUDE, ATTITUDE_QUATERNION,
GLOBAL_POSITION_INT, LOCAL_POSITION_NED, GPS_RAW_INT, VFR_HUD, ALTITUDE, HOME_POSITION,
EXTENDED_SYS_STATE, SERVO_OUTPUT_RAW, ...) serves one ``memory://`` link whose other end is
this tap's frame sink; every frame it sends is written to the run's tlog with the stamp of the
HIL frames (the run's wall-clock start plus the sim time), so the two streams interleave in
time order.

The server is hooked in from the outside and only reads the run:

* its schedule runs on the **sim clock** (``poll(now)`` is given the sim time), so the
  telemetry has its QGroundControl rates in the replay whatever the run's speed; it is polled
  every :data:`POLL_PERIOD_US` of sim time (the fastest of those rates is 10 Hz);
* the vehicle it shows is the stand-in's estimate (as on a live link), with the battery the
  plant reports;
* the run flies its own commander (the paper's mission, or the step test); the ground-station
  server is given a display :class:`~hitl_bridge.autopilot.commander.commander.Commander` that
  mirrors it each poll (armed, VTOL state, landed state; mode Mission for a mission run, Hold
  otherwise) and commands nothing.

Nothing it does reaches the plant or the autopilot's inputs: the run's actuator and state
hashes are those of a run without it.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

from hitl_bridge.autopilot.commander.commander import (
    Commander,
    CommanderParams,
    FlightMode,
    LandedState,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.mavlink.mav import Framer, TlogWriter
from hitl_bridge.mavlink.transport import open_transport
from hitl_bridge.standin.standin_gcs import StandInGcs

#: sim time between two polls of the ground-station server (µs): 50 Hz, five times the
#: fastest rate of the QGroundControl link (10 Hz: at 10 Hz polls a float due time falling a
#: hair after its poll loses a message now and then)
POLL_PERIOD_US = 20_000
_names = itertools.count()


class GcsTelemetryTap:
    """Call after every plant step (module doc); ``close()`` at the end. ``run``: the run
    (:class:`~hitl_bridge.experiments.runner.Run`); ``writer``: its tlog;
    ``clock_us``: the stamp of a frame written now (the HIL frames' clock)."""

    def __init__(self, run: Any, writer: TlogWriter, clock_us: Callable[[], int]) -> None:
        self.run = run
        self.writer = writer
        self.clock_us = clock_us
        ap = run.autopilot
        self.mission = getattr(run.commander, "mission", None) is not None
        url = f"memory://gcs-tlog-{next(_names)}"
        self.display = Commander(CommanderParams())
        flying = ap.commander
        # StandInGcs makes the commander it is given the autopilot's: the run keeps its own
        # (the display one only shows the run's state to the server)
        self.gcs = StandInGcs(ap, [url], commander=self.display)
        ap.commander = flying
        self.sink = open_transport(url)  # the other end of the server's link
        self.framer = Framer()
        self.next_us = 0
        self.last_us = 0
        self.frames = 0

    def __call__(self, plant: Any) -> None:
        t = plant.time_us
        if t < self.last_us:  # a new epoch (the loopback's reset): the sim clock from 0
            self.next_us = 0
        self.last_us = t
        if t < self.next_us:
            return
        self.next_us = t + POLL_PERIOD_US
        ap = self.run.autopilot
        cm = self.display
        cm.t_s = t * 1e-6
        cm.armed = bool(ap.armed)
        cm.vtol_state = ap.vtol_state
        cm.landed_state = LandedState.ON_GROUND if ap.landed else LandedState.IN_AIR
        cm.mode = FlightMode.MISSION if self.mission else FlightMode.HOLD
        est = ap.last_estimate
        # the display commander is never stepped: it is shown this tick's inputs as the
        # autopilot's own commander is given them (CommanderInputs), and the estimate
        prev = cm.inputs
        cm.inputs = CommanderInputs(
            t_s=cm.t_s, pos_ned_m=prev.pos_ned_m if est is None else est.pos_ned_m,
            vel_ned_m_s=prev.vel_ned_m_s if est is None else est.vel_ned_m_s,
            vtol_state=ap.vtol_state, landed=bool(ap.landed),
            heading_rad=prev.heading_rad if est is None else float(est.euler_rad[2]),
            estimator_valid=ap.estimate_valid(est),
            battery_remaining=prev.battery_remaining)
        if est is not None:
            cm.pos_ned_m = est.pos_ned_m.copy()
            cm.vel_ned_m_s = est.vel_ned_m_s.copy()
        view = self.gcs.vehicle_view()
        bat = getattr(plant, "battery", None)
        if bat is not None:  # what the simulator reports of the pack (the view is ours)
            view.battery_voltage_v = float(bat.voltage_v)
            view.battery_current_a = float(bat.current_a)
            view.battery_remaining_pct = (100.0 * float(bat.remaining)
                                          if math.isfinite(bat.remaining) else -1.0)
        server = self.gcs.server
        server.vehicle = view
        server.poll(cm.t_s)
        t_us = self.clock_us()
        for f in self.framer.feed(self.sink.recv(0.0)):
            self.writer.write(f.frame, t_us)
            self.frames += 1

    def close(self) -> None:
        self.gcs.close()
        self.sink.close()
