"""Ground-station forwarding: the simulator owns the autopilot link, so it relays everything
that is not HIL traffic between that link and the ground-station endpoints, both ways.

Skip list (PROTOCOL.md): HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS and
HIL_CONTROLS are never forwarded (they are the simulator's private loop, and 77-93 byte frames at
250 Hz would flood a ground station), nor is SETUP_SIGNING (a signing key must never leave the
link it was meant for). Frames are relayed as received (raw bytes: the sender's sysid, compid,
sequence and signature are kept, as a MAVLink router does). Default endpoints:
``udpout://127.0.0.1:14550`` (QGroundControl) and ``udpout://127.0.0.1:14540`` (MAVSDK/MAVROS).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.mav import MavEndpoint, RawFrame
from hitl_bridge.mavlink.transport import Transport, open_transport

log = logging.getLogger(__name__)


#: message ids that never cross between the autopilot link and a ground station
NEVER_FORWARDED = frozenset({
    mavlink2.MAVLINK_MSG_ID_HIL_SENSOR,
    mavlink2.MAVLINK_MSG_ID_HIL_GPS,
    mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
    mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS,
    mavlink2.MAVLINK_MSG_ID_HIL_CONTROLS,
    mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING,
})


@dataclass(slots=True)
class ForwardCounters:
    to_gcs: int = 0  #: frames relayed autopilot -> ground stations (counted once per frame)
    from_gcs: int = 0  #: frames relayed ground station -> autopilot
    blocked: int = 0  #: frames withheld by the skip list (either direction)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Forwarder:
    """Relays non-HIL frames between one autopilot endpoint and N ground-station transports.

    ``poll_interval_s`` bounds how often :meth:`poll` reads the ground-station sockets (a
    ground station talks at a few hundred frames per second at most; reading it every physics
    tick would cost a syscall per endpoint per tick).
    """

    def __init__(self, gcs: Sequence[str | Transport] = (), *,
                 poll_interval_s: float = 0.005) -> None:
        self.endpoints: list[MavEndpoint] = []
        try:
            for link in gcs:
                tr = open_transport(link) if isinstance(link, str) else link
                self.endpoints.append(MavEndpoint(tr, 1, 1))
        except (OSError, ValueError):
            self.close()
            raise
        self.poll_interval_s = poll_interval_s
        self.counters = ForwardCounters()
        self._next_poll = 0.0

    @property
    def enabled(self) -> bool:
        return bool(self.endpoints)

    def to_gcs(self, frame: RawFrame) -> None:
        """Relay one frame that came from the autopilot (skip list applied)."""
        if frame.msg_id in NEVER_FORWARDED:
            self.counters.blocked += 1
            return
        if not self.endpoints:
            return
        for ep in self.endpoints:
            ep.transport.send(frame.frame)
            ep.counters.frames_out += 1
        self.counters.to_gcs += 1

    def poll(self, autopilot: MavEndpoint, now: float | None = None) -> int:
        """Read every ground-station endpoint without waiting and relay its frames to the
        autopilot link (skip list applied); at most once per ``poll_interval_s``. Returns the
        number relayed."""
        if not self.endpoints:
            return 0
        now = time.monotonic() if now is None else now
        if now < self._next_poll:
            return 0
        self._next_poll = now + self.poll_interval_s
        n = 0
        for ep in self.endpoints:
            for f in ep.recv_frames(0.0):
                if f.msg_id in NEVER_FORWARDED:
                    self.counters.blocked += 1
                    continue
                autopilot.transport.send(f.frame)
                autopilot.counters.frames_out += 1
                if autopilot.tlog is not None:
                    autopilot.tlog.write(f.frame)
                n += 1
        self.counters.from_gcs += n
        return n

    def close(self) -> None:
        for ep in self.endpoints:
            ep.close()
