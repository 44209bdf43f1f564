"""Transports on real sockets (127.0.0.1, ephemeral ports), a real pseudo-terminal, memory."""

from __future__ import annotations

import os
import socket
import threading
import time
import tty

import pytest

from hitl_bridge.mavlink.transport import (
    SerialTransport,
    TcpClientTransport,
    TcpServerTransport,
    UdpTransport,
    memory_pair,
    open_transport,
)


def recv_exactly(t: object, n: int, timeout_s: float = 2.0) -> bytes:
    """Collect n bytes from a transport's recv within timeout_s (each recv is bounded)."""
    got = b""
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        got += t.recv(0.05)  # type: ignore[attr-defined]
    return got


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("url", ["tcpin://127.0.0.1", "tcp://:5", "udpin://h:99999", "foo://x:1",
                                 "serial://", "serial:///dev/x?baud=fast", "memory://",
                                 "127.0.0.1:4560", "tcpin://127.0.0.1:4560/path"])
def test_bad_url_names_url_and_schemes(url: str) -> None:
    with pytest.raises(ValueError) as err:
        open_transport(url)
    assert repr(url) in str(err.value)
    if "schemes" in str(err.value):
        assert "tcpin://" in str(err.value) and "memory://" in str(err.value)


def test_memory_pair_both_directions_and_named_registry() -> None:
    a, b = memory_pair()
    a.send(b"abc")
    a.send(b"def")
    assert b.recv(0.1) == b"abcdef"
    b.send(b"xyz")
    assert a.recv(0.1) == b"xyz"
    assert a.recv(0.0) == b"" and a.counters.timeouts == 0  # a poll is not a timeout
    assert a.recv(0.01) == b"" and a.counters.timeouts == 1
    assert (a.counters.bytes_out, b.counters.bytes_in) == (6, 6)
    x, y = open_transport("memory://ci-loop"), open_transport("memory://ci-loop")
    x.send(b"hello")
    assert y.recv(0.1) == b"hello"
    x.close()
    assert not y.connected
    y.send(b"lost")
    assert y.counters.dropped == 1


@pytest.mark.parametrize("threaded", [True, False])
def test_memory_pair_threaded_and_single_thread_agree(threaded: bool) -> None:
    # The loopback's lock-free pair must move the same bytes with the same counters and the
    # same bounded-queue drop policy as the threaded one.
    a, b = memory_pair("st", max_bytes=8, threaded=threaded)
    a.send(b"abc")
    a.send(bytearray(b"def"))  # type: ignore[arg-type]  # a bytes-like object is accepted
    a.send(b"xyz")  # 9 > 8 bytes queued: dropped
    assert b.recv(0.0) == b"abcdef" and b.recv(0.0) == b""
    b.send(b"12")
    assert a.recv(0.01) == b"12"
    assert a.recv(0.01) == b"" and a.counters.timeouts == 1
    a.send(b"12345678")  # the queue drained: fits again
    assert b.recv(0.0) == b"12345678"
    assert (a.counters.bytes_out, a.counters.dropped, b.counters.bytes_in) == (14, 1, 14)
    a.close()
    assert not a.connected and not b.connected
    b.send(b"lost")
    assert b.counters.dropped == 1


def test_memory_recv_wakes_on_send_from_another_thread() -> None:
    a, b = memory_pair()
    threading.Timer(0.05, lambda: a.send(b"late")).start()
    assert b.recv(2.0) == b"late"


@pytest.mark.network
def test_tcpin_accepts_the_next_client_after_a_disconnect() -> None:
    server = open_transport("tcpin://127.0.0.1:0")
    assert isinstance(server, TcpServerTransport)
    try:
        server.send(b"nobody")  # no client yet: dropped, not raised
        assert server.counters.dropped == 1 and not server.connected
        for n in (1, 2, 3):
            c = socket.create_connection(("127.0.0.1", server.port), timeout=2)
            c.sendall(b"ping%d" % n)
            assert recv_exactly(server, 5) == b"ping%d" % n
            assert server.epoch == n and server.counters.reconnects == n - 1
            accepted = server._client
            assert accepted is not None
            assert accepted.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0
            server.send(b"pong")
            assert c.recv(16) == b"pong"
            c.close()
            # the server notices the end of stream inside a bounded recv
            assert recv_exactly(server, 1, timeout_s=0.3) == b""
            assert not server.connected
    finally:
        server.close()


@pytest.mark.network
def test_tcpin_new_client_replaces_a_stale_one() -> None:
    server = TcpServerTransport("tcpin://test", "127.0.0.1", 0)
    try:
        old = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        assert server.wait_for_client(2.0)
        new = socket.create_connection(("127.0.0.1", server.port), timeout=2)
        new.sendall(b"new")
        assert recv_exactly(server, 3) == b"new"
        assert server.epoch == 2
        server.send(b"to-new")
        assert new.recv(16) == b"to-new"
        old.close()
        new.close()
    finally:
        server.close()


@pytest.mark.network
def test_tcp_client_retries_until_the_server_appears() -> None:
    port = free_tcp_port()
    client = open_transport(f"tcp://127.0.0.1:{port}")
    assert isinstance(client, TcpClientTransport)
    try:
        t0 = time.monotonic()
        assert client.recv(0.05) == b""  # refused: bounded wait, no raise
        assert time.monotonic() - t0 < 1.0
        client.send(b"early")
        assert client.counters.dropped == 1 and not client.connected
        listener = socket.create_server(("127.0.0.1", port))
        listener.settimeout(2)
        assert client.wait_connected(2.0)
        peer, _ = listener.accept()
        client.send(b"hello")
        assert peer.recv(16) == b"hello"
        peer.sendall(b"world")
        assert recv_exactly(client, 5) == b"world"
        # server side restarts: the client reconnects and starts a new epoch
        peer.close()
        assert recv_exactly(client, 1, timeout_s=0.3) == b""
        assert client.wait_connected(2.0)
        peer2, _ = listener.accept()
        assert client.epoch == 2 and client.counters.reconnects == 1
        peer2.close()
        listener.close()
    finally:
        client.close()


@pytest.mark.network
def test_udpin_replies_to_the_last_sender_and_udpout_sends() -> None:
    server = open_transport("udpin://127.0.0.1:0")
    assert isinstance(server, UdpTransport)
    try:
        server.send(b"x")  # nobody has spoken yet
        assert server.counters.dropped == 1
        c1 = open_transport(f"udpout://127.0.0.1:{server.port}")
        c2 = open_transport(f"udpout://127.0.0.1:{server.port}")
        c1.send(b"one")
        assert recv_exactly(server, 3) == b"one"
        server.send(b"r1")
        assert recv_exactly(c1, 2) == b"r1"
        c2.send(b"two")
        assert recv_exactly(server, 3) == b"two"
        server.send(b"r2")
        assert recv_exactly(c2, 2) == b"r2"
        assert c1.recv(0.05) == b""  # the reply went to the last sender only
        assert server.epoch == 2
        c1.close()
        c2.close()
    finally:
        server.close()


@pytest.mark.network
def test_udpout_without_listener_does_not_raise() -> None:
    port = free_tcp_port()  # very likely no UDP listener there either
    c = open_transport(f"udpout://127.0.0.1:{port}")
    try:
        c.send(b"void")
        assert c.recv(0.05) == b""  # an ICMP refusal is swallowed
    finally:
        c.close()


@pytest.mark.serial
def test_serial_over_a_pseudo_terminal_pair() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    try:
        port = open_transport(f"serial://{name}?baud=921600")
        assert isinstance(port, SerialTransport) and port.connected and port.epoch == 1
        assert port.recv(0.02) == b""
        os.write(master, b"\xfd\x01from-fc")
        assert recv_exactly(port, 9) == b"\xfd\x01from-fc"
        frame = bytes(range(256)) * 2  # every byte value passes untranslated (raw mode)
        port.send(frame)
        got = b""
        deadline = time.monotonic() + 2
        while len(got) < len(frame) and time.monotonic() < deadline:
            got += os.read(master, 4096)
        assert got == frame
        assert port.counters.bytes_out == len(frame) and port.counters.bytes_in == 9
        port.close()
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.serial
def test_serial_missing_device_is_an_oserror() -> None:
    with pytest.raises(OSError, match="ttyDOESNOTEXIST"):
        open_transport("serial:///dev/ttyDOESNOTEXIST?baud=57600")


def test_pymavlink_connection_on_a_memory_link() -> None:
    """TransportMavfile: pymavlink's ground-station API on a ``memory://`` pair. A HEARTBEAT
    sent by one end is what wait_heartbeat returns at the other, field for field, in
    MAVLink 2 (the v2 magic 0xFD on the wire) and from the sender's system; a signed frame
    carries its 13-byte signature; mavutil's process-wide dialect is left alone."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as m2

    from hitl_bridge.mavlink.mavfile import TransportMavfile

    dialect = mavutil.current_dialect
    a_end, b_end = memory_pair("mavfile")
    a = TransportMavfile(a_end, source_system=1, source_component=1)
    b = TransportMavfile(b_end)  # a ground station: 255/190
    seen: list[bytes] = []
    try:
        a.mav.heartbeat_send(m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_PX4, 81, 7, 4, 3)
        hb = b.wait_heartbeat(timeout=2.0)
        assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == \
            (m2.MAV_TYPE_QUADROTOR, m2.MAV_AUTOPILOT_PX4, 81, 7, 4)
        assert hb.get_msgbuf()[0] == 0xFD
        b.setup_signing(bytes(range(32)), sign_outgoing=True)
        b.mav.command_long_send(1, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        cmd = a.recv_match(type="COMMAND_LONG", blocking=True, timeout=2.0)
        assert cmd is not None and cmd.get_srcSystem() == 255 and cmd.param1 == 1.0
        seen.append(bytes(cmd.get_msgbuf()))
        # signed: the incompat flag and 13 signature bytes after header, payload and CRC
        assert seen[0][2] & 0x01 and len(seen[0]) == 10 + seen[0][1] + 2 + 13
        assert b.recv_match(blocking=True, timeout=0.05) is None  # nothing came back
    finally:
        a.close()
        b.close()
    assert mavutil.current_dialect == dialect
