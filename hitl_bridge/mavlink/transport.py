"""Byte transports chosen by URL: TCP server/client, UDP in/out, serial, in-process memory.

``open_transport(url)`` returns a :class:`Transport`; every transport has the same small
lifecycle: ``send(data)``, ``recv(timeout_s)``, ``close()``, ``connected``, ``epoch`` and a
:class:`LinkCounters`. Transports move bytes only; MAVLink framing lives in :mod:`.mav`.

Policies (the same for every transport):

* ``recv(timeout_s)`` waits at most ``timeout_s`` seconds and returns ``b""`` on timeout
  (counted in ``timeouts`` when ``timeout_s > 0``). It never blocks forever.
* ``send(data)`` never raises for a missing or broken peer: the bytes are dropped and counted
  in ``dropped`` (PX4 may restart at any moment; the simulator must survive it). A send that
  cannot complete within ``send_timeout_s`` also drops the link's current connection.
* A new connection (``tcpin`` accepting, ``tcp`` connecting, a reopened serial port) increments
  ``epoch``; the lockstep scheduler reads it to start a new time epoch. Every connection after
  the first also increments ``counters.reconnects``.
* The server side never closes the autopilot's socket on a recoverable error: PX4 does not
  reconnect after the simulator closes it (PROTOCOL.md).

URLs: ``tcpin://host:port``, ``tcp://host:port``, ``udpin://host:port``, ``udpout://host:port``,
``serial:///dev/ttyACM0?baud=921600``, ``memory://name``.
"""

from __future__ import annotations

import abc
import collections
import errno
import logging
import select
import socket
import threading
import time
from dataclasses import asdict, dataclass
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger(__name__)

SCHEMES = ("tcpin", "tcp", "udpin", "udpout", "serial", "memory")

#: Largest read per ``recv`` call (bytes). A MAVLink 2 frame is at most 280 bytes.
RECV_CHUNK = 65536


@dataclass(slots=True)
class LinkCounters:
    """Per-link counters. Byte-level fields are filled by the transport, frame-level fields by
    :class:`hitl_bridge.mavlink.mav.MavEndpoint` (which shares the transport's instance)."""

    # transport (bytes, connections, waits)
    bytes_in: int = 0
    bytes_out: int = 0
    dropped: int = 0  #: send() calls whose bytes were discarded (no peer, peer gone, timeout)
    #: of ``dropped``: the peer was not reading (a serial port whose output buffer was full:
    #: the frame is dropped whole instead of waiting, so real time goes on)
    full: int = 0
    #: of ``dropped``: a frame the port took in part and could not finish within the serial
    #: write timeout (the far end then sees one damaged frame)
    write_stalls: int = 0
    reconnects: int = 0  #: connections after the first one
    timeouts: int = 0  #: recv() calls with timeout_s > 0 that returned no byte
    # framing (MavEndpoint)
    frames_in: int = 0  #: CRC-checked frames of a known message id
    frames_out: int = 0
    bad_crc: int = 0  #: candidate frames (a start marker) that failed their CRC or header check
    unknown_ids: int = 0  #: candidates with a message id outside the dialect (cannot be checked)
    garbage_bytes: int = 0  #: bytes skipped while looking for a start marker

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


#: PX4 SITL's ground-station ports: QGroundControl (UDP 14550) and the API port (14540)
DEFAULT_GCS_URLS = ("udpout://127.0.0.1:14550", "udpout://127.0.0.1:14540")

class Transport(abc.ABC):
    """A bidirectional byte link. One reader and one writer thread at most (no locks inside,
    except in the memory transport whose two ends live in different threads)."""

    url: str
    counters: LinkCounters
    #: number of connections seen so far (0 = never connected); bumps on every new peer
    epoch: int

    def __init__(self, url: str) -> None:
        self.url = url
        self.counters = LinkCounters()
        self.epoch = 0

    @abc.abstractmethod
    def send(self, data: bytes) -> None:
        """Send ``data``; on no/broken peer drop it and count ``dropped`` (never raises)."""

    @abc.abstractmethod
    def recv(self, timeout_s: float) -> bytes:
        """Return the bytes available within ``timeout_s`` seconds (``b""`` on timeout)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the OS resources. Idempotent."""

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """True if a peer is there to receive what ``send`` sends."""

    def _new_connection(self) -> None:
        self.epoch += 1
        if self.epoch > 1:
            self.counters.reconnects += 1
        log.info("%s: connection %d", self.url, self.epoch)

    def _got(self, data: bytes, timeout_s: float) -> bytes:
        if data:
            self.counters.bytes_in += len(data)
        elif timeout_s > 0:
            self.counters.timeouts += 1
        return data

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url} epoch={self.epoch}>"


def _wait_readable(sock: socket.socket | int, timeout_s: float) -> bool:
    ready, _, _ = select.select([sock], [], [], max(0.0, timeout_s))
    return bool(ready)


def _writable(fd: int) -> bool:
    _, ready, _ = select.select([], [fd], [], 0.0)
    return bool(ready)


def _send_all(sock: socket.socket, data: bytes, timeout_s: float) -> None:
    """``sendall`` on a non-blocking socket: what the kernel does not take at once is sent
    as the socket becomes writable, within ``timeout_s`` in all (TimeoutError after)."""
    try:
        sent = sock.send(data)
    except BlockingIOError:
        sent = 0
    if sent == len(data):
        return
    view = memoryview(data)[sent:]
    deadline = time.monotonic() + timeout_s
    while view:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([], [sock], [], left)[1]:
            raise TimeoutError("send timed out")
        try:
            view = view[sock.send(view):]
        except BlockingIOError:
            continue


# --------------------------------------------------------------------------- TCP server
class TcpServerTransport(Transport):
    """``tcpin://host:port``: owns the listening socket (PX4 SITL connects to TCP 4560).

    Serves one client at a time. When the client disconnects the next one is accepted; a new
    client arriving while one is connected replaces it (a restarted PX4 whose old socket has
    not been noticed dead yet). ``port`` may be 0: :attr:`port` tells the one bound.
    """

    def __init__(self, url: str, host: str, port: int, send_timeout_s: float = 1.0) -> None:
        super().__init__(url)
        self.send_timeout_s = send_timeout_s
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind((host, port))
        except OSError as exc:
            self._listener.close()
            raise OSError(exc.errno, f"{url}: cannot listen ({exc.strerror})") from None
        self._listener.listen(1)
        self._listener.setblocking(False)
        self.port: int = self._listener.getsockname()[1]
        self._client: socket.socket | None = None

    @property
    def connected(self) -> bool:
        return self._client is not None

    def _accept(self) -> None:
        try:
            client, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        # non-blocking, waits by our own select (recv) and _send_all (send): a socket with a
        # timeout costs a poll() before every recv and send, two syscalls per lockstep step
        client.setblocking(False)
        if self._client is not None:
            log.warning("%s: new client %s replaces the connected one", self.url, addr)
            self._client.close()
        self._client = client
        self._new_connection()

    def _drop_client(self, why: str) -> None:
        log.warning("%s: client gone (%s); waiting for the next one", self.url, why)
        if self._client is not None:
            self._client.close()
        self._client = None

    def wait_for_client(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a client (returns ``connected``)."""
        if self._client is None and _wait_readable(self._listener, timeout_s):
            self._accept()
        return self.connected

    def send(self, data: bytes) -> None:
        if self._client is None:
            self.counters.dropped += 1
            return
        try:
            _send_all(self._client, data, self.send_timeout_s)
            self.counters.bytes_out += len(data)
        except TimeoutError:
            # The peer stopped reading; part of the frame may be out: the stream is corrupt.
            self.counters.dropped += 1
            self._drop_client("send timed out")
        except OSError as exc:
            self.counters.dropped += 1
            self._drop_client(exc.strerror or str(exc))

    def recv(self, timeout_s: float) -> bytes:
        deadline = time.monotonic() + timeout_s
        while True:
            watch: list[socket.socket] = [self._listener]
            if self._client is not None:
                watch.append(self._client)
            remaining = deadline - time.monotonic()
            ready, _, _ = select.select(watch, [], [], max(0.0, remaining))
            if self._listener in ready:
                self._accept()
            client = self._client
            if client is not None and client in ready:
                try:
                    data = client.recv(RECV_CHUNK)
                except (BlockingIOError, InterruptedError, TimeoutError):
                    data = None
                except OSError as exc:
                    self._drop_client(exc.strerror or str(exc))
                    data = None
                else:
                    if not data:
                        self._drop_client("end of stream")
                if data:
                    return self._got(data, timeout_s)
            if time.monotonic() >= deadline:
                return self._got(b"", timeout_s)

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        self._listener.close()


# --------------------------------------------------------------------------- TCP client
class TcpClientTransport(Transport):
    """``tcp://host:port``: connects, and reconnects after a disconnect, with a bounded backoff
    (first retry after ``min_backoff_s`` = 0.5 ms like PX4, doubling up to ``max_backoff_s``).

    Connecting happens inside ``recv`` (within its timeout) and at ``send`` time (one
    non-waiting attempt), so no call blocks longer than its stated bound.
    """

    def __init__(self, url: str, host: str, port: int, min_backoff_s: float = 0.0005,
                 max_backoff_s: float = 0.5, send_timeout_s: float = 1.0) -> None:
        super().__init__(url)
        self.host, self.port = host, port
        self.min_backoff_s, self.max_backoff_s = min_backoff_s, max_backoff_s
        self.send_timeout_s = send_timeout_s
        self._sock: socket.socket | None = None
        self._backoff_s = min_backoff_s
        self._next_try = 0.0
        self._warned = False

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def _try_connect(self, timeout_s: float) -> None:
        now = time.monotonic()
        if self._sock is not None or now < self._next_try:
            return
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.settimeout(max(1e-3, min(timeout_s, self.send_timeout_s)))
        try:
            sock.connect((self.host, self.port))
        except OSError as exc:
            sock.close()
            if not self._warned:
                log.info("%s: waiting for the server (%s)", self.url, exc.strerror or exc)
                self._warned = True
            self._next_try = now + self._backoff_s
            self._backoff_s = min(2 * self._backoff_s, self.max_backoff_s)
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self.send_timeout_s)
        self._sock = sock
        self._backoff_s = self.min_backoff_s
        self._warned = False
        self._new_connection()

    def _drop(self, why: str) -> None:
        log.warning("%s: connection lost (%s); reconnecting", self.url, why)
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._next_try = 0.0

    def wait_connected(self, timeout_s: float) -> bool:
        """Retry connecting for up to ``timeout_s`` seconds (returns ``connected``)."""
        deadline = time.monotonic() + timeout_s
        while self._sock is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._try_connect(remaining)
            if self._sock is None:
                time.sleep(max(0.0, min(self._next_try - time.monotonic(), remaining)))
        return self.connected

    def send(self, data: bytes) -> None:
        self._try_connect(0.0)
        if self._sock is None:
            self.counters.dropped += 1
            return
        try:
            self._sock.sendall(data)
            self.counters.bytes_out += len(data)
        except OSError as exc:
            self.counters.dropped += 1
            self._drop(exc.strerror or str(exc))

    def recv(self, timeout_s: float) -> bytes:
        deadline = time.monotonic() + timeout_s
        if self._sock is None:
            self.wait_connected(timeout_s)
        sock = self._sock
        if sock is None:
            return self._got(b"", timeout_s)
        if not _wait_readable(sock, deadline - time.monotonic()):
            return self._got(b"", timeout_s)
        try:
            data = sock.recv(RECV_CHUNK)
        except (BlockingIOError, InterruptedError, TimeoutError):
            data = b""
        except OSError as exc:
            self._drop(exc.strerror or str(exc))
            data = b""
        else:
            if not data:
                self._drop("end of stream")
        return self._got(data, timeout_s)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


# --------------------------------------------------------------------------- UDP
class UdpTransport(Transport):
    """``udpin://host:port`` binds and replies to the last sender; ``udpout://host:port``
    sends to that address (from an ephemeral port) and receives the replies.

    A new sender address on ``udpin`` counts as a new connection (``epoch``).
    """

    def __init__(self, url: str, host: str, port: int, listen: bool) -> None:
        super().__init__(url)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._peer: tuple[str, int] | None = None
        if listen:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self._sock.bind((host, port))
            except OSError as exc:
                self._sock.close()
                raise OSError(exc.errno, f"{url}: cannot bind ({exc.strerror})") from None
        else:
            self._peer = (host, port)
            self._sock.bind(("0.0.0.0", 0))
            self.epoch = 1
        self._listen = listen
        self.port: int = self._sock.getsockname()[1]

    @property
    def connected(self) -> bool:
        return self._peer is not None

    def send(self, data: bytes) -> None:
        if self._peer is None:
            self.counters.dropped += 1
            return
        try:
            self._sock.sendto(data, self._peer)
            self.counters.bytes_out += len(data)
        except OSError:
            # ENOBUFS / EAGAIN / ICMP-refused: a datagram link loses the datagram, nothing else
            self.counters.dropped += 1

    def recv(self, timeout_s: float) -> bytes:
        deadline = time.monotonic() + timeout_s
        while True:
            if _wait_readable(self._sock, deadline - time.monotonic()):
                try:
                    data, addr = self._sock.recvfrom(RECV_CHUNK)
                except (BlockingIOError, InterruptedError):
                    data, addr = b"", None
                except OSError as exc:
                    # Linux reports an earlier ICMP port-unreachable here (udpout, no listener)
                    if exc.errno != errno.ECONNREFUSED:
                        log.warning("%s: %s", self.url, exc)
                    data, addr = b"", None
                if data:
                    if self._listen and addr != self._peer:
                        self._peer = addr
                        self._new_connection()
                    return self._got(data, timeout_s)
            if time.monotonic() >= deadline:
                return self._got(b"", timeout_s)

    def close(self) -> None:
        self._sock.close()


# --------------------------------------------------------------------------- serial
class SerialTransport(Transport):
    """``serial:///dev/ttyACM0?baud=921600`` through pyserial (POSIX: waits with select).

    If the device disappears (USB unplugged, flight controller rebooting) the port is closed and
    reopened by later ``recv`` calls at most every ``reopen_interval_s``; a reopen is a new epoch.

    A send never stalls real time: when the port cannot take more bytes (the flight controller
    is not reading, its USB buffer is full) the frame is dropped whole and counted in ``full``;
    a frame the port took in part waits at most :attr:`write_timeout_s` for the rest (counted
    in ``write_stalls`` if it times out). pyserial's own blocking write with a 1 s timeout,
    used before, let one slow reader stop the simulation for seconds.
    """

    #: longest wait for the rest of a frame the port has taken in part (s): 5 periods at 250 Hz
    write_timeout_s = 0.02

    def __init__(self, url: str, device: str, baud: int, reopen_interval_s: float = 0.5) -> None:
        super().__init__(url)
        import serial  # local: only serial links need pyserial at import time

        self._serial_mod = serial
        self.device, self.baud = device, baud
        self.reopen_interval_s = reopen_interval_s
        self._port: serial.Serial | None = None
        self._next_open = 0.0
        self._open()
        if self._port is None:
            raise OSError(errno.ENODEV, f"{url}: cannot open {device}")

    def _open(self) -> None:
        try:
            port = self._serial_mod.Serial(self.device, self.baud, timeout=0,
                                           write_timeout=self.write_timeout_s)
        except (OSError, self._serial_mod.SerialException) as exc:
            log.debug("%s: open failed: %s", self.url, exc)
            self._next_open = time.monotonic() + self.reopen_interval_s
            return
        self._port = port
        self._new_connection()

    def _lost(self, exc: Exception) -> None:
        log.warning("%s: port lost (%s); will reopen", self.url, exc)
        if self._port is not None:
            try:
                self._port.close()
            except (OSError, self._serial_mod.SerialException):
                pass
        self._port = None
        self._next_open = time.monotonic() + self.reopen_interval_s

    @property
    def connected(self) -> bool:
        return self._port is not None

    def send(self, data: bytes) -> None:
        if self._port is None:
            self.counters.dropped += 1
            return
        try:
            if not _writable(self._port.fileno()):
                self.counters.dropped += 1
                self.counters.full += 1
                return
            n = self._port.write(data)
            self.counters.bytes_out += int(n or 0)
        except self._serial_mod.SerialTimeoutException:
            self.counters.dropped += 1
            self.counters.write_stalls += 1
        except (OSError, self._serial_mod.SerialException) as exc:
            self.counters.dropped += 1
            self._lost(exc)

    def recv(self, timeout_s: float) -> bytes:
        if self._port is None:
            if time.monotonic() >= self._next_open:
                self._open()
            if self._port is None:
                time.sleep(max(0.0, min(timeout_s, self._next_open - time.monotonic())))
                return self._got(b"", timeout_s)
        port = self._port
        try:
            if not _wait_readable(port.fileno(), timeout_s):
                return self._got(b"", timeout_s)
            data = bytes(port.read(max(1, port.in_waiting)))
        except (OSError, self._serial_mod.SerialException) as exc:
            self._lost(exc)
            data = b""
        return self._got(data, timeout_s)

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None


# --------------------------------------------------------------------------- memory
class _Pipe:
    """One direction of a memory link: a byte queue with a condition variable."""

    def __init__(self, max_bytes: int) -> None:
        self.chunks: collections.deque[bytes] = collections.deque()
        self.size = 0
        self.max_bytes = max_bytes
        self.cond = threading.Condition()
        self.closed = False


class MemoryTransport(Transport):
    """One end of an in-process byte pipe pair (loopback CI, tests): see :func:`memory_pair`.

    Each direction buffers at most ``max_bytes``; beyond that ``send`` drops (counted), like a
    full socket buffer would block — a bounded queue instead of unbounded memory.
    """

    def __init__(self, url: str, tx: _Pipe, rx: _Pipe) -> None:
        super().__init__(url)
        self._tx, self._rx = tx, rx
        self.epoch = 1

    @property
    def connected(self) -> bool:
        return not (self._tx.closed or self._rx.closed)

    def send(self, data: bytes) -> None:
        tx = self._tx
        with tx.cond:
            if tx.closed or tx.size + len(data) > tx.max_bytes:
                self.counters.dropped += 1
                return
            tx.chunks.append(bytes(data))
            tx.size += len(data)
            tx.cond.notify()
        self.counters.bytes_out += len(data)

    def recv(self, timeout_s: float) -> bytes:
        rx = self._rx
        with rx.cond:
            if not rx.chunks and timeout_s > 0 and not rx.closed:
                rx.cond.wait_for(lambda: bool(rx.chunks) or rx.closed, timeout_s)
            if not rx.chunks:
                data = b""
            elif len(rx.chunks) == 1:
                data = rx.chunks.popleft()
            else:
                data = b"".join(rx.chunks)
                rx.chunks.clear()
            rx.size -= len(data)
        return self._got(data, timeout_s)

    def close(self) -> None:
        for pipe in (self._tx, self._rx):
            with pipe.cond:
                pipe.closed = True
                pipe.cond.notify_all()


class SingleThreadMemoryTransport(MemoryTransport):
    """A :class:`MemoryTransport` for a pair whose two ends are served by one thread (the
    in-process loopback steps bridge and peer by hand): no lock, no condition variable, and
    ``recv`` never waits (nothing can arrive while this thread waits). Same bytes, same
    counters, same drop policy as the threaded pair."""

    def send(self, data: bytes) -> None:
        tx = self._tx
        n = len(data)
        if tx.closed or tx.size + n > tx.max_bytes:
            self.counters.dropped += 1
            return
        tx.chunks.append(data if type(data) is bytes else bytes(data))
        tx.size += n
        self.counters.bytes_out += n

    def recv(self, timeout_s: float) -> bytes:
        chunks = self._rx.chunks
        if not chunks:
            if timeout_s > 0:
                self.counters.timeouts += 1
            return b""
        data = chunks.popleft() if len(chunks) == 1 else b"".join(chunks)
        chunks.clear()
        self._rx.size -= len(data)
        self.counters.bytes_in += len(data)
        return data

    def close(self) -> None:
        self._tx.closed = self._rx.closed = True


def memory_pair(name: str = "pair", max_bytes: int = 1 << 20, *,
                threaded: bool = True) -> tuple[MemoryTransport, MemoryTransport]:
    """Two connected in-process transports: what one sends the other receives.
    ``threaded=False``: both ends are used from one thread only
    (:class:`SingleThreadMemoryTransport`, no locking; a ``recv`` with a timeout returns at
    once)."""
    a_to_b, b_to_a = _Pipe(max_bytes), _Pipe(max_bytes)
    cls = MemoryTransport if threaded else SingleThreadMemoryTransport
    return (cls(f"memory://{name}#a", a_to_b, b_to_a),
            cls(f"memory://{name}#b", b_to_a, a_to_b))


_MEMORY_LOCK = threading.Lock()
_MEMORY_WAITING: dict[str, MemoryTransport] = {}


def _open_memory(name: str) -> MemoryTransport:
    # First open of a name creates the pair and returns end a; the second open returns end b
    # and forgets the name (a third open starts a new pair).
    with _MEMORY_LOCK:
        other = _MEMORY_WAITING.pop(name, None)
        if other is not None:
            return other
        a, b = memory_pair(name)
        _MEMORY_WAITING[name] = b
        return a


# --------------------------------------------------------------------------- factory
def _host_port(url: str, netloc: str) -> tuple[str, int]:
    host, sep, port_text = netloc.rpartition(":")
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ValueError(f"bad transport URL {url!r}: expected host:port with a port 0-65535")
    return host, int(port_text)


def open_transport(url: str) -> Transport:
    """Open the transport named by ``url`` (see the module doc for the schemes).

    Raises ``ValueError`` naming the URL and the accepted schemes if the URL is malformed,
    ``OSError`` if the OS refuses (port in use, no such serial device).
    """
    parts = urlsplit(url)
    scheme = parts.scheme
    accepted = ", ".join(f"{s}://" for s in SCHEMES)
    if scheme not in SCHEMES or "://" not in url:
        raise ValueError(f"bad transport URL {url!r}: accepted schemes are {accepted} "
                         f"(e.g. tcpin://0.0.0.0:4560, serial:///dev/ttyACM0?baud=921600)")
    if scheme == "memory":
        name = parts.netloc + parts.path
        if not name:
            raise ValueError(f"bad transport URL {url!r}: expected memory://NAME")
        return _open_memory(name)
    if scheme == "serial":
        query = parse_qs(parts.query)
        baud_text = query.pop("baud", ["921600"])[-1]
        if query or not baud_text.isdigit() or int(baud_text) <= 0 or not parts.path:
            raise ValueError(f"bad transport URL {url!r}: expected serial:///dev/NAME?baud=N")
        return SerialTransport(url, parts.path, int(baud_text))
    host, port = _host_port(url, parts.netloc)
    if parts.path not in ("", "/") or parts.query:
        raise ValueError(f"bad transport URL {url!r}: expected {scheme}://host:port only")
    if scheme == "tcpin":
        return TcpServerTransport(url, host, port)
    if scheme == "tcp":
        return TcpClientTransport(url, host, port)
    return UdpTransport(url, host, port, listen=(scheme == "udpin"))
