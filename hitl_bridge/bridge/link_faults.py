"""Link faults on a real-time link (delay, jitter, frame loss) and the ``kind: faults`` file.

:class:`FaultyTransport` wraps any :class:`~hitl_bridge.mavlink.transport.Transport`: each
``send`` (one MAVLink frame from the bridge) is lost with probability ``loss``, or delivered
``delay_ms`` + U(0, ``jitter_ms``) later, never before an earlier frame (a serial line or a
socket does not reorder); received bytes are held back by the same delay and jitter. Lost
frames are counted in the link's ``dropped`` counter and in :attr:`FaultyTransport.lost`. The
faults act between ``start_s`` and ``end_s`` of wall time after the wrapper opened; the random
generator is seeded from ``seed`` (the same seed, the same losses for the same calls).

A faults file (``kind: faults``) holds plant faults (``faults:``, the scenario syntax,
:mod:`hitl_bridge.sim.faults`) and optionally ``link:`` faults; ``hitl-bridge sitl --faults
FILE`` and ``hitl-bridge hitl --faults FILE`` apply it (link faults only on the real-time HITL
link: a lockstep link that loses a frame just stalls).
"""

from __future__ import annotations

import collections
import random
import time
from collections.abc import Callable
from dataclasses import dataclass

from hitl_bridge.core.config import Invalid, num, register_kind
from hitl_bridge.mavlink.transport import Transport
from hitl_bridge.sim.faults import FaultSpec


@dataclass(frozen=True, kw_only=True)
class LinkFaultParams:
    delay_ms: float = num(0.0, ge=0, le=10_000)
    jitter_ms: float = num(0.0, ge=0, le=10_000)
    #: probability that one sent frame is lost
    loss: float = num(0.0, ge=0, le=1)
    start_s: float = num(0.0, ge=0)
    end_s: float | None = num(None, gt=0)
    seed: int = num(0, ge=0)

    def validate(self) -> None:
        if self.end_s is not None and self.end_s <= self.start_s:
            raise Invalid("end_s", f"a time after start_s ({self.start_s:g} s)", self.end_s)


@register_kind("faults")
@dataclass(frozen=True, kw_only=True)
class FaultFile:
    """``kind: faults``: plant faults and link faults for ``sitl`` / ``hitl``."""

    faults: tuple[FaultSpec, ...] = ()
    link: LinkFaultParams | None = None


class FaultyTransport(Transport):
    """``inner`` with :class:`LinkFaultParams` applied (module doc). ``clock``: seconds."""

    def __init__(self, inner: Transport, params: LinkFaultParams,
                 clock: Callable[[], float] = time.monotonic) -> None:
        # the link's counters are the inner transport's: the endpoint above shares them
        self.url = inner.url
        self.counters = inner.counters
        self.inner = inner
        self.p = params
        self._clock = clock
        self._t0 = clock()
        self._rng = random.Random(params.seed)
        self._out: collections.deque[tuple[float, bytes]] = collections.deque()
        self._in: collections.deque[tuple[float, bytes]] = collections.deque()
        self._last_out = -1.0
        self._last_in = -1.0
        self.lost = 0
        self.delayed = 0

    @property  # type: ignore[override]
    def epoch(self) -> int:
        return self.inner.epoch

    @epoch.setter
    def epoch(self, value: int) -> None:
        self.inner.epoch = value

    @property
    def connected(self) -> bool:
        return self.inner.connected

    def _active(self, now: float) -> bool:
        t = now - self._t0
        return t >= self.p.start_s and (self.p.end_s is None or t < self.p.end_s)

    def _due(self, now: float, last: float) -> float:
        d = self.p.delay_ms * 1e-3
        if self.p.jitter_ms > 0.0:
            d += self._rng.uniform(0.0, self.p.jitter_ms * 1e-3)
        return max(now + d, last)

    def _flush(self, now: float) -> None:
        while self._out and self._out[0][0] <= now:
            self.inner.send(self._out.popleft()[1])

    def send(self, data: bytes) -> None:
        now = self._clock()
        self._flush(now)
        if not self._active(now):
            if self._out:  # keep the order behind what is still held
                self._out.append((now, data))
            else:
                self.inner.send(data)
            return
        if self.p.loss > 0.0 and self._rng.random() < self.p.loss:
            self.lost += 1
            self.counters.dropped += 1
            return
        if self.p.delay_ms > 0.0 or self.p.jitter_ms > 0.0:
            self._last_out = self._due(now, self._last_out)
            self._out.append((self._last_out, data))
            self.delayed += 1
            self._flush(now)
        else:
            self.inner.send(data)

    def recv(self, timeout_s: float) -> bytes:
        deadline = self._clock() + max(timeout_s, 0.0)
        while True:
            now = self._clock()
            self._flush(now)
            if self._in and self._in[0][0] <= now:
                out = bytearray()
                while self._in and self._in[0][0] <= now:
                    out += self._in.popleft()[1]
                return bytes(out)
            wait = deadline - now
            if self._in:
                wait = min(wait, self._in[0][0] - now)
            if self._out:
                wait = min(wait, self._out[0][0] - now)
            data = self.inner.recv(max(wait, 0.0))
            now = self._clock()
            if data:
                if self._active(now) and (self.p.delay_ms > 0.0 or self.p.jitter_ms > 0.0):
                    self._last_in = self._due(now, self._last_in)
                    self._in.append((self._last_in, data))
                elif self._in:
                    self._in.append((now, data))
                else:
                    return data
            if now >= deadline and not (self._in and self._in[0][0] <= now):
                self._flush(now)
                return b""

    def close(self) -> None:
        self.inner.close()
