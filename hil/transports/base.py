"""What every transport shares: the request/reply discipline, resynchronisation, and the framed byte stream.

A transport moves telegram bytes (``nxt_proto``) to one brick and back.  Each link module (``usb``, ``serial``,
``bt``, ``tcp``, ``nxtserver``, ``emu``) only supplies the few primitives that differ — open, write one telegram,
read one reply, drain, close — and :class:`Transport` does the rest (pyserial URL-handler shape):

- one request in flight: a :class:`threading.Lock` serialises callers;
- the reply's type byte and opcode are checked against the request; replies to other opcodes are dropped;
- fields a reply echoes from its request (port, handle, module id, local inbox, buffer — found by name in the
  command table) must match, so a late reply to an earlier GetOutputState of port A is not taken for port B's;
- on a timeout :class:`~hil.errors.LinkTimeout` is raised and the link is marked *dirty*: before the next request
  the transport drains its input and sends a *barrier*: a ReadIOMap of the Output module whose byte count is a
  fresh token (1–32, rotating), so its reply is recognisable even when earlier barriers timed out too.  The brick
  answers in order, so everything received before the barrier's reply is a late answer to an earlier request and
  is discarded.  The next request therefore never gets the reply meant for one that timed out.
"""

from __future__ import annotations

import functools
import socket
import threading
import time
from typing import Protocol

import construct as cs

from nxt_proto.codec import REPLIES, REQUESTS, ReadIOMap, decode_request, error_reply
from nxt_proto.commands import COMMANDS, Command
from nxt_proto.constants import NO_REPLY_BIT, REQUEST_TYPES, ModuleId, TelegramType
from nxt_proto.framing import bt_frame
from nxt_proto.status import ProtocolError

from ..errors import DeviceNotFound, LinkClosed, LinkError, LinkTimeout, describe_request

__all__ = [
    "Clock", "WallClock", "WALL_CLOCK", "Transport", "FramedStreamTransport", "ReplyScanner",
    "reply_length_bounds", "echoes_match", "USB_LIMITS", "BLUETOOTH_LIMITS",
]

#: Data bytes per Read / Write: USB replies and requests are one 64-byte packet (reference §3: Read ≤ 58 data
#: bytes, Write ≤ 61).  Bluetooth: 118 like nxt-python's devfile backend — a Read reply of 6 + 118 bytes stays
#: below the 122-byte extended-read threshold and a Write of 4 + 118 bytes fits the brick's 128-byte receive buffer,
#: so neither needs the extended forms.
USB_LIMITS = (58, 61)
BLUETOOTH_LIMITS = (118, 118)

_MAX_REPLY = 0xFFFF
_BARRIER_TOKENS = 32  #: ReadIOMap counts used as barrier tokens (an Output IO-map record is 32 bytes)
_ECHOED = ("port", "handle", "module_id", "local_inbox", "buffer")


def _echo_checks(cmd: Command) -> tuple[tuple[int, int, int], ...]:
    """(request offset, reply offset, width) of fields the reply echoes, from the table's fixed layouts."""
    req_l, rep_l = REQUESTS[cmd]._layout, REPLIES[cmd]._layout

    def offsets(layout) -> dict[str, tuple[int, int]]:
        out, off = {}, layout.header
        for spec in layout.fields:
            try:
                size = spec.con.sizeof()
            except cs.SizeofError:
                break
            out[spec.name] = (off, size)
            off += size
        return out

    req, rep = offsets(req_l), offsets(rep_l)
    return tuple((req[n][0], rep[n][0], req[n][1]) for n in _ECHOED if n in req and n in rep and req[n][1] == rep[n][1])


_ECHO = {cmd: _echo_checks(cmd) for cmd in COMMANDS.values()}


def echoes_match(telegram: bytes, reply: bytes) -> bool:
    """True unless a success reply carries an echoed field (port, handle, …) that differs from the request's."""
    cmd = COMMANDS.get((bool(telegram[0] & 0x01), telegram[1]))
    if cmd is None or len(reply) < 3 or reply[2] != 0:
        return True
    for rq, rp, width in _ECHO[cmd]:
        if len(telegram) >= rq + width and len(reply) >= rp + width and telegram[rq:rq + width] != reply[rp:rp + width]:
            return False
    return True


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    """The host's clock: what real links (and the real-time emulator) run on."""

    @staticmethod
    def monotonic() -> float:
        return time.monotonic()

    @staticmethod
    def sleep(seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)

    def __repr__(self) -> str:
        return "WallClock()"


WALL_CLOCK = WallClock()


@functools.cache
def _reply_shape(cmd: Command) -> tuple[int, bool]:
    """(fixed reply length including ``02 op status``, whether a variable tail follows)."""
    fixed = len(error_reply(cmd, 0))
    try:
        cmd.reply.sizeof()
    except cs.SizeofError:
        return fixed, True
    return fixed, False


def reply_length_bounds(telegram: bytes) -> tuple[int, int]:
    """(shortest, longest) length of a *success* reply to this request (bytes, without framing), from the table.

    A success reply has the fixed layout plus, for counted tails (Read, ReadIOMap, PollCommand…), at most the count
    the request asked for.  Error replies (status ≠ 0) may be as short as 3 bytes and no longer than the longest.
    """
    cmd = COMMANDS.get((bool(telegram[0] & 0x01), telegram[1]))
    if cmd is None:
        return 3, _MAX_REPLY
    fixed, tail = _reply_shape(cmd)
    if not tail:
        return fixed, fixed
    try:
        count = getattr(decode_request(telegram).message, "count", None)
    except ProtocolError:
        count = None
    return fixed, fixed + count if isinstance(count, int) else _MAX_REPLY


def _same_count(barrier: bytes, reply: bytes) -> bool:
    """The barrier's reply: module id and count echo the token (an error reply cannot be told apart: accept it)."""
    return reply[2] != 0 or (reply[3:7] == barrier[2:6] and reply[7:9] == barrier[8:10])


def _check_telegram(telegram: bytes, reply: bool) -> bytes:
    telegram = bytes(telegram)
    if len(telegram) < 2:
        raise ValueError(f"a request telegram has at least type and opcode, got {telegram.hex()!r}")
    if telegram[0] not in REQUEST_TYPES:
        raise ValueError(f"byte 0 of {telegram.hex()!r} is 0x{telegram[0]:02X}, not a request type")
    wants = not telegram[0] & NO_REPLY_BIT
    if reply and not wants:
        raise ValueError(f"{describe_request(telegram)} has the no-reply bit set; use send() for it")
    if not reply and wants:
        raise ValueError(f"{describe_request(telegram)} asks for a reply; use request() for it")
    return telegram


class Transport:
    """Base of every link.  Subclasses set ``link``, ``max_read``, ``max_write`` and implement the primitives."""

    #: "usb" | "bluetooth" | "emu"
    link: str = "usb"
    max_read: int = USB_LIMITS[0]
    max_write: int = USB_LIMITS[1]

    def __init__(self, url: str):
        self.url = url
        self.clock: Clock = WALL_CLOCK
        self._lock = threading.Lock()
        self._closed = False
        self._dirty = False
        self._barrier_token = 0
        #: replies and bytes discarded while resynchronising (for diagnostics)
        self.dropped_replies = 0
        self.timeouts = 0

    # -- public API ---------------------------------------------------------------------------------------------
    def request(self, telegram: bytes, timeout_s: float = 1.0) -> bytes:
        """Send a reply-wanted telegram and return its reply (``02 op status …``)."""
        telegram = _check_telegram(telegram, reply=True)
        with self._lock:
            self._check_open()
            if self._dirty:
                self._resync(telegram, timeout_s)
            return self._exchange(telegram, timeout_s)

    def send(self, telegram: bytes) -> None:
        """Send a no-reply telegram (type 0x80 / 0x81)."""
        telegram = _check_telegram(telegram, reply=False)
        with self._lock:
            self._check_open()
            self._guard(self._write, telegram)

    def close(self) -> None:
        """Close the link; idempotent.  Does not wait for a request in flight (its read fails instead)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._close()
        except OSError:
            pass

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.url} link={self.link} {state}>"

    # -- the request discipline ---------------------------------------------------------------------------------
    def _exchange(self, telegram: bytes, timeout_s: float, accept=echoes_match) -> bytes:
        self._guard(self._write, telegram)
        start = time.monotonic()
        deadline = start + timeout_s
        bounds = reply_length_bounds(telegram)
        while True:
            reply = self._guard(self._read_reply, telegram[1], bounds, deadline)
            if reply is None:
                self._dirty = True
                self.timeouts += 1
                raise LinkTimeout(telegram, self.url, timeout_s, time.monotonic() - start)
            if accept(telegram, reply):
                return reply
            self.dropped_replies += 1  # a late reply to an earlier request with the same opcode

    def _resync(self, telegram: bytes, timeout_s: float) -> None:
        self._guard(self._drain)
        self._barrier_token = self._barrier_token % _BARRIER_TOKENS + 1
        barrier = ReadIOMap(module_id=int(ModuleId.OUTPUT), offset=0, count=self._barrier_token).encode()
        try:
            self._exchange(barrier, timeout_s, accept=_same_count)
        except LinkTimeout:
            raise LinkTimeout(telegram, self.url, timeout_s) from None
        self._dirty = False

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except LinkError:
            raise
        except OSError as exc:
            if self._closed:
                raise LinkClosed(f"{self.url} is closed", self.url) from exc
            raise LinkClosed(f"{self.url}: link failed: {exc}{self._peer_said()}", self.url) from exc

    def _peer_said(self) -> str:
        """Text the peer sent before failing (our emulator explains a refused connection in one line)."""
        text = getattr(self, "_recent", b"").decode("ascii", "replace")
        at = text.find("nxt-hil")
        return f": {text[at:].strip()!r}" if at >= 0 else ""

    def _check_open(self) -> None:
        if self._closed:
            raise LinkClosed(f"{self.url} is closed", self.url)

    # -- primitives (per link) ----------------------------------------------------------------------------------
    def _write(self, telegram: bytes) -> None:
        raise NotImplementedError

    def _read_reply(self, opcode: int, bounds: tuple[int, int], deadline: float) -> bytes | None:
        """One reply ``02 opcode …`` (others dropped) read before ``deadline`` (time.monotonic), or None.

        ``bounds`` is :func:`reply_length_bounds` of the request."""
        raise NotImplementedError

    def _drain(self) -> None:
        """Discard whatever input is already waiting."""

    def _close(self) -> None:
        raise NotImplementedError


class ReplyScanner:
    """Finds ``LL LL 02 op …`` (a length-prefixed reply to ``op``) in a Bluetooth-framed byte stream.

    The brick side decodes with :class:`nxt_proto.framing.BluetoothDecoder`; the host knows which reply it waits
    for, so it scans for exactly that: a prefix between 3 and the request's longest possible reply followed by the
    reply type and the opcode.  A success status (0) also needs at least the fixed reply length.  Anything else —
    line noise, a late reply to another opcode — is skipped a byte at a time, so garbage that happens to look like a
    length prefix cannot swallow the real reply.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.dropped = 0

    def feed(self, data: bytes) -> None:
        self._buf += data

    def clear(self) -> None:
        self.dropped += len(self._buf)
        self._buf.clear()

    def next_reply(self, opcode: int, bounds: tuple[int, int]) -> bytes | None:
        """The next reply to ``opcode`` whose length fits ``bounds`` (success) or 3..max (error), or None."""
        lo, hi = bounds
        buf = self._buf
        marker = bytes((TelegramType.REPLY, opcode))
        while len(buf) >= 2:
            length = buf[0] | buf[1] << 8
            if 3 <= length <= hi:
                if len(buf) < 5:
                    return None
                if buf[2] == TelegramType.REPLY and buf[3] == opcode and not (buf[4] == 0 and length < lo):
                    if len(buf) < 2 + length:
                        return None
                    reply = bytes(buf[2: 2 + length])
                    del buf[: 2 + length]
                    return reply
            # No reply to ``opcode`` starts here.  One can only start two bytes before a "02 op": jump to the next
            # (at C speed: a departed client's backlog can be hundreds of KiB), keeping a tail that may begin one.
            j = buf.find(marker, 3)
            skip = j - 2 if j >= 0 else max(1, len(buf) - 3)
            del buf[:skip]
            self.dropped += skip
        return None


class FramedStreamTransport(Transport):
    """A byte stream with Bluetooth framing (2-byte LE length): serial ports, RFCOMM sockets, our TCP endpoint."""

    link = "bluetooth"
    max_read, max_write = BLUETOOTH_LIMITS

    def __init__(self, url: str):
        super().__init__(url)
        self._scanner = ReplyScanner()
        self._recent = b""  # the last bytes received, to quote when the peer closes

    def _receive(self, timeout_s: float) -> bytes:
        data = self._raw_read(timeout_s)
        if data:
            self._recent = (self._recent + data)[-256:]
        return data

    # stream primitives
    def _raw_write(self, data: bytes) -> None:
        raise NotImplementedError

    def _raw_read(self, timeout_s: float) -> bytes:
        """Bytes available within ``timeout_s`` (b"" when none came); raise LinkClosed at end of stream."""
        raise NotImplementedError

    def _write(self, telegram: bytes) -> None:
        self._drain()  # cheap on a stream: stale bytes never reach the scanner
        self._raw_write(bt_frame(telegram))

    def _read_reply(self, opcode: int, bounds: tuple[int, int], deadline: float) -> bytes | None:
        while True:
            reply = self._scanner.next_reply(opcode, bounds)
            if reply is not None:
                return reply
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._scanner.feed(self._receive(remaining))

    def _drain(self) -> None:
        while True:
            data = self._receive(0.0)
            if not data:
                break
        self._scanner.clear()

    def _eof(self) -> LinkClosed:
        """The peer closed; quote any text it sent (our emulator explains a refused connection this way)."""
        return LinkClosed(f"{self.url}: the other end closed the connection{self._peer_said()}", self.url)


class SocketStreamMixin:
    """``_raw_read`` / ``_raw_write`` / ``_close`` over a connected stream socket (TCP, RFCOMM)."""

    _sock = None
    #: how long a write may wait for a peer that does not read (the drain before it left the socket non-blocking)
    write_timeout_s = 5.0

    def _connect_tcp(self, address: tuple[str, int], timeout_s: float, hint: str) -> None:
        """Connect to ``address`` with Nagle off; DeviceNotFound naming the URL, the address and ``hint``."""
        try:
            sock = socket.create_connection(address, timeout=timeout_s)
        except OSError as exc:
            raise DeviceNotFound(f"{self.url}: cannot connect to {address[0]}:{address[1]}: {exc} ({hint})",
                                 self.url) from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock

    def _raw_write(self, data: bytes) -> None:
        self._sock.settimeout(self.write_timeout_s)
        try:
            self._sock.sendall(data)
        except TimeoutError:
            # part of the frame may be out: the stream is torn, so the link is closed rather than left to mislead
            self._closed = True
            try:
                self._sock.close()
            except OSError:
                pass
            raise LinkClosed(f"{self.url}: the peer has not taken the request for {self.write_timeout_s:g} s; "
                             "link closed", self.url) from None

    def _raw_read(self, timeout_s: float) -> bytes:

        self._sock.settimeout(max(0.0, timeout_s))
        try:
            data = self._sock.recv(4096)
        except (TimeoutError, BlockingIOError):
            return b""
        if not data:
            raise self._eof()
        return data

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
