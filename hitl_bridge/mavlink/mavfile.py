"""A pymavlink connection (``mavutil.mavfile``) on any transport of :mod:`.transport`.

pymavlink's ground-station API (``recv_match``, ``wait_heartbeat``, ``mav.command_long_send``,
``setup_signing``, ``write``) reads and writes sockets, serial ports and files only; this
subclass feeds it from one of our transports instead, so a ground station can talk to the
stand-in over ``memory://`` (the tests: the protocol without a socket) as well as over UDP.
Written here because pymavlink has no transport hook: ``mavfile`` is the documented base its
own ``mavudp``/``mavtcp``/``mavserial`` subclass the same way (``recv``, ``write``, ``select``,
``close``). MAVLink 2 and the common dialect from the first byte (``mavutil``'s default is
MAVLink 1 of ardupilotmega until it sees a MAVLink 2 frame, and then it switches the process's
global dialect; this class touches no global).
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.transport import Transport, open_transport


class TransportMavfile(mavutil.mavfile):  # type: ignore[misc]  # pymavlink is untyped
    """pymavlink's ``mavfile`` on ``transport`` (or the URL of one, opened here), sending as
    ``source_system``/``source_component`` (a ground station's 255/190 by default). Closing
    it closes the transport."""

    def __init__(self, transport: Transport | str, source_system: int = 255,
                 source_component: int = 190) -> None:
        self.transport = transport if isinstance(transport, Transport) else \
            open_transport(transport)
        self._pending = b""
        super().__init__(None, self.transport.url, source_system=source_system,
                         source_component=source_component)
        self.mav = mavlink2.MAVLink(self, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.WIRE_PROTOCOL_VERSION = "2.0"
        self.first_byte = False  # no auto-detection: it would switch mavutil's global dialect

    def recv(self, n: int | None = None) -> bytes:
        """What has arrived (all of it: the parser keeps what is beyond one frame)."""
        data = self._pending + self.transport.recv(0.0)
        self._pending = b""
        return data

    def select(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for bytes (kept for the next :meth:`recv`)."""
        if not self._pending:
            self._pending = self.transport.recv(max(0.0, timeout))
        return bool(self._pending)

    def write(self, buf: bytes | bytearray) -> None:
        self.transport.send(bytes(buf))

    def close(self) -> None:
        self.transport.close()
