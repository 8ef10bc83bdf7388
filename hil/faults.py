"""Fault injection on the client side: links that drop, delay, duplicate, split and corrupt bytes (seeded).

Two levels, one :class:`FaultPlan` shape:

- **byte level, under the framing** — :func:`inject` swaps the socket of a ``tcp://`` / ``nxt-server://``
  transport (or the port of a ``serial://`` one) for a proxy that applies a plan to every chunk written
  (``to_brick``) and read (``to_host``).  The transport's own framing, scanner and resynchronisation see the damaged
  stream exactly as they would see a bad radio link.
- **telegram level, any transport** — :class:`FaultyTransport` wraps any transport (``emu://``, ``usb://``, …) and
  applies a plan to whole request and reply telegrams; it is itself a :class:`~hil.transports.base.Transport`, so
  the request discipline under test (one request in flight, opcode check, barrier resynchronisation after a
  timeout) is the project's own.

Every decision comes from one ``random.Random(seed)``, so a failing run is replayed by its seed.  What a fault
means on a chunk (or telegram) of bytes:

- ``drop``: a random slice of it vanishes (the whole telegram at telegram level);
- ``delay``: it (and, since a stream keeps its order, everything after it) arrives ``delay_s`` later;
- ``duplicate``: it arrives twice;
- ``split``: it arrives in two pieces (two writes / two reads);
- ``corrupt``: one to three of its bytes are replaced by random ones.

No checksum protects an NXT telegram (RFCOMM and USB carry their own CRCs, which is why real links rarely corrupt):
a corrupted payload byte with an intact header is indistinguishable from a real answer.  What the client must
guarantee is that it never pairs a reply with the wrong *request* — which the opcode check and the barrier give —
and that it recovers once the link is clean again.
"""

from __future__ import annotations

import random
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from nxt_proto.constants import REQUEST_TYPES
from nxt_proto.framing import expected_reply_length

from .errors import LinkError, LinkTimeout
from .transports.base import Transport

__all__ = ["FaultPlan", "FaultStats", "ChunkFaults", "FaultySocket", "FaultySerialPort", "FaultyTransport",
           "inject", "CLEAN"]


@dataclass(frozen=True)
class FaultPlan:
    """Probabilities per chunk (byte level) or per telegram (telegram level); each fault is drawn independently."""

    drop: float = 0.0
    delay: float = 0.0
    duplicate: float = 0.0
    split: float = 0.0
    corrupt: float = 0.0
    #: range of an injected delay, seconds
    delay_s: tuple[float, float] = (0.001, 0.02)

    @property
    def clean(self) -> bool:
        return not (self.drop or self.delay or self.duplicate or self.split or self.corrupt)

    @classmethod
    def uniform(cls, p: float, delay_s: tuple[float, float] = (0.001, 0.02)) -> FaultPlan:
        """Every fault with probability ``p``."""
        return cls(p, p, p, p, p, delay_s)


CLEAN = FaultPlan()


@dataclass
class FaultStats:
    """How many of each fault were injected, per direction."""

    chunks: int = 0
    drop: int = 0
    delay: int = 0
    duplicate: int = 0
    split: int = 0
    corrupt: int = 0
    bytes_dropped: int = 0

    def total(self) -> int:
        return self.drop + self.delay + self.duplicate + self.split + self.corrupt

    def __str__(self) -> str:
        return (f"{self.chunks} chunks: {self.drop} dropped ({self.bytes_dropped} B), {self.delay} delayed, "
                f"{self.duplicate} duplicated, {self.split} split, {self.corrupt} corrupted")


class ChunkFaults:
    """Applies a plan to chunks: ``apply(data)`` → ``[(delay_s, piece), …]`` in the order they arrive."""

    def __init__(self, plan: FaultPlan, rng: random.Random, whole: bool = False):
        self.plan = plan
        self.rng = rng
        self.whole = whole  #: telegram level: a drop loses everything, a split cuts in two
        self.stats = FaultStats()
        self.enabled = True

    def apply(self, data: bytes) -> list[tuple[float, bytes]]:
        plan, rng, st = self.plan, self.rng, self.stats
        st.chunks += 1
        if not self.enabled or plan.clean or not data:
            return [(0.0, bytes(data))]
        buf = bytearray(data)
        if rng.random() < plan.corrupt:
            st.corrupt += 1
            for _ in range(rng.randint(1, min(3, len(buf)))):
                buf[rng.randrange(len(buf))] = rng.randrange(256)
        if rng.random() < plan.drop:
            st.drop += 1
            if self.whole:
                st.bytes_dropped += len(buf)
                return []
            start = rng.randrange(len(buf))
            end = rng.randint(start + 1, len(buf))
            st.bytes_dropped += end - start
            del buf[start:end]
            if not buf:
                return []
        delay = 0.0
        if rng.random() < plan.delay:
            st.delay += 1
            delay = rng.uniform(*plan.delay_s)
        pieces = [bytes(buf)]
        if len(buf) > 1 and rng.random() < plan.split:
            st.split += 1
            cut = rng.randrange(1, len(buf))
            pieces = [bytes(buf[:cut]), bytes(buf[cut:])]
        out = [(delay, pieces[0])] + [(0.0, p) for p in pieces[1:]]
        if rng.random() < plan.duplicate:
            st.duplicate += 1
            out += [(0.0, p) for p in pieces]
        return out


class _Inbound:
    """Received chunks with their release times: what a faulty link has delivered so far, in order."""

    def __init__(self, faults: ChunkFaults):
        self.faults = faults
        self.queue: deque[tuple[float, bytes]] = deque()
        self._last_release = 0.0

    def add(self, data: bytes) -> None:
        now = time.monotonic()
        for delay, piece in self.faults.apply(data):
            release = max(now + delay, self._last_release)  # a stream never reorders
            self._last_release = release
            self.queue.append((release, piece))

    def due(self) -> int:
        now = time.monotonic()
        return sum(len(p) for t, p in self.queue if t <= now)

    def pop_due(self, n: int) -> bytes | None:
        if not self.queue or self.queue[0][0] > time.monotonic():
            return None
        release, piece = self.queue.popleft()
        if len(piece) > n:
            self.queue.appendleft((release, piece[n:]))
            piece = piece[:n]
        return piece

    def next_release(self) -> float | None:
        return self.queue[0][0] if self.queue else None


class FaultySocket:
    """A connected stream socket whose traffic goes through two :class:`ChunkFaults` (to the brick, to the host).

    Implements what the socket transports use: ``sendall``, ``send``, ``recv``, ``settimeout``, ``gettimeout``,
    ``setsockopt``, ``fileno``, ``close``.  ``recv`` keeps socket semantics: it raises ``TimeoutError`` when nothing
    is due within the timeout and returns ``b""`` only at the real end of the stream.
    """

    def __init__(self, sock: socket.socket, to_brick: ChunkFaults, to_host: ChunkFaults):
        self.sock = sock
        self.to_brick = to_brick
        self.inbound = _Inbound(to_host)
        self._timeout: float | None = sock.gettimeout()
        self._eof = False
        self._lock = threading.Lock()

    # -- outgoing -----------------------------------------------------------------------------------------
    def sendall(self, data: bytes) -> None:
        with self._lock:
            self.sock.settimeout(self._timeout)  # the caller's write timeout reaches the real socket
            for delay, piece in self.to_brick.apply(bytes(data)):
                if delay > 0:
                    time.sleep(delay)
                self.sock.sendall(piece)

    def send(self, data: bytes) -> int:
        self.sendall(data)
        return len(data)

    # -- incoming -----------------------------------------------------------------------------------------
    def settimeout(self, timeout: float | None) -> None:
        self._timeout = timeout

    def gettimeout(self) -> float | None:
        return self._timeout

    def recv(self, n: int) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        first = True  # always look at the real socket once, even with a zero timeout
        while True:
            piece = self.inbound.pop_due(n)
            if piece is not None:
                return piece
            if self._eof and not self.inbound.queue:
                return b""
            now = time.monotonic()
            if deadline is not None and now >= deadline and not first:
                raise TimeoutError("timed out")
            first = False
            wait = None if deadline is None else deadline - now
            release = self.inbound.next_release()
            if release is not None:
                wait = release - now if wait is None else min(wait, release - now)
            self._read_real(None if wait is None else max(0.0, wait))

    def _read_real(self, wait: float | None) -> None:
        if self._eof:
            if wait is not None and wait > 0:
                time.sleep(wait)
            return
        self.sock.settimeout(None if wait is None else max(0.0, wait))
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return
        if not data:
            self._eof = True
            return
        self.inbound.add(data)

    # -- the rest -----------------------------------------------------------------------------------------
    def setsockopt(self, *args: Any) -> None:
        self.sock.setsockopt(*args)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class FaultySerialPort:
    """A pyserial port proxy with the same two fault streams (``write``/``flush``/``read``/``in_waiting``)."""

    def __init__(self, port: Any, to_brick: ChunkFaults, to_host: ChunkFaults):
        self.port = port
        self.to_brick = to_brick
        self.inbound = _Inbound(to_host)
        self.timeout: float | None = port.timeout

    def write(self, data: bytes) -> int:
        for delay, piece in self.to_brick.apply(bytes(data)):
            if delay > 0:
                time.sleep(delay)
            self.port.write(piece)
            self.port.flush()
        return len(data)

    def flush(self) -> None:
        self.port.flush()

    @property
    def in_waiting(self) -> int:
        self._pull(0.0)
        return self.inbound.due()

    def _pull(self, wait: float) -> None:
        self.port.timeout = max(0.0, wait)
        data = self.port.read(max(1, self.port.in_waiting))
        if data:
            self.inbound.add(data)

    def read(self, n: int = 1) -> bytes:
        deadline = time.monotonic() + (self.timeout or 0.0)
        while True:
            piece = self.inbound.pop_due(n)
            if piece is not None:
                return piece
            now = time.monotonic()
            if now >= deadline:
                return b""
            release = self.inbound.next_release()
            wait = deadline - now if release is None else min(deadline - now, max(0.0, release - now))
            self._pull(wait)

    def close(self) -> None:
        self.port.close()


def inject(transport: Transport, to_brick: FaultPlan = CLEAN, to_host: FaultPlan = CLEAN,
           seed: int = 0) -> tuple[ChunkFaults, ChunkFaults]:
    """Put byte-level faults under the framing of a stream transport (``tcp``, ``nxt-server``, ``serial``).

    Returns the two :class:`ChunkFaults` (to the brick, to the host): set ``.enabled = False`` to make the link
    clean again, read ``.stats`` for what was injected.
    """
    rng = random.Random(seed)
    out, back = ChunkFaults(to_brick, rng), ChunkFaults(to_host, rng)
    if getattr(transport, "_sock", None) is not None:
        transport._sock = FaultySocket(transport._sock, out, back)  # type: ignore[attr-defined]
    elif getattr(transport, "_port", None) is not None:
        transport._port = FaultySerialPort(transport._port, out, back)  # type: ignore[attr-defined]
        # the wrapper holds delayed bytes the real fd no longer shows: wait through its timeout, not select()
        transport._fd = None  # type: ignore[attr-defined]
    else:
        raise TypeError(f"{transport!r} has no byte stream to inject faults into; use FaultyTransport")
    return out, back


class FaultyTransport(Transport):
    """Telegram-level faults around any transport (see the module doc).

    Requests are delivered to ``inner`` (``request`` for reply-wanted telegrams, ``send`` for the others; a
    telegram corrupted into a non-request type is lost, as the brick would drop it), replies go through the
    ``to_host`` plan into an in-order queue that :meth:`_read_reply` serves.  Because ``inner`` is synchronous, a
    request whose reply was dropped has nothing in flight: the timeout is reported at once (``wait_timeouts=True``
    waits it out on the wall clock instead).
    """

    def __init__(self, inner: Transport, to_brick: FaultPlan = CLEAN, to_host: FaultPlan = CLEAN, seed: int = 0,
                 inner_timeout_s: float = 1.0, wait_timeouts: bool = False,
                 on_deliver: Callable[[bytes], None] | None = None):
        super().__init__(f"faulty+{getattr(inner, 'url', 'transport')}")
        self.inner = inner
        rng = random.Random(seed)
        # a USB request is one bulk transfer: splitting it would be a host bug, not a link fault
        self.to_brick = ChunkFaults(replace(to_brick, split=0.0), rng, whole=True)
        self.to_host = ChunkFaults(to_host, rng, whole=True)
        self.inbound = _Inbound(self.to_host)
        self.clock = inner.clock
        self.link = inner.link
        self.max_read, self.max_write = inner.max_read, inner.max_write
        self.inner_timeout_s = inner_timeout_s
        self.wait_timeouts = wait_timeouts
        self.on_deliver = on_deliver
        self.delivered = 0  #: telegrams that reached the inner transport

    @property
    def enabled(self) -> bool:
        return self.to_brick.enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        self.to_brick.enabled = self.to_host.enabled = value

    def _write(self, telegram: bytes) -> None:
        # as the stream transports do: replies already waiting are stale by now
        self._drain()
        for delay, piece in self.to_brick.apply(telegram):
            if delay > 0:
                time.sleep(delay)
            self._deliver(piece)

    def _deliver(self, telegram: bytes) -> None:
        if len(telegram) < 2 or telegram[0] not in REQUEST_TYPES:
            return
        self.delivered += 1
        if self.on_deliver is not None:
            self.on_deliver(telegram)
        if telegram[0] & 0x80:
            self.inner.send(telegram)
            return
        try:
            reply = self.inner.request(telegram, self.inner_timeout_s)
        except LinkTimeout:
            return
        except LinkError as exc:
            if self.inner.closed:
                raise
            del exc  # e.g. an emu brick answering a corrupted opcode: treat as a lost reply
            return
        self.inbound.add(reply)

    def _read_reply(self, opcode: int, max_len: int, deadline: float) -> bytes | None:
        reply = b""
        while True:
            piece = self.inbound.pop_due(1 << 16)
            if piece is None:
                release = self.inbound.next_release()
                now = time.monotonic()
                if release is None:
                    if self.wait_timeouts and deadline > now:
                        time.sleep(deadline - now)
                    return None
                if release > deadline:
                    if self.wait_timeouts and deadline > now:
                        time.sleep(deadline - now)
                    return None
                time.sleep(max(0.0, release - now))
                continue
            if not reply:
                if len(piece) < 2 or piece[0] != 0x02 or piece[1] != opcode:
                    self.dropped_replies += 1
                    continue
                reply = piece
            else:
                reply += piece
            need = expected_reply_length(reply) if len(reply) >= 3 else None
            if need is not None and need <= len(reply):
                return reply[:need]

    def _drain(self) -> None:
        while self.inbound.pop_due(1 << 16) is not None:
            self.dropped_replies += 1

    def _close(self) -> None:
        self.inner.close()

