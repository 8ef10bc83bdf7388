"""``nxt-server://HOST:PORT``: the dialect of nxt-python's ``nxt-server`` (default port 2727), also served by
``nxt-hil emulate --nxt-server``.

Raw telegrams, no length prefix.  On connecting the client sends 0x98 and the server answers the ASCII link type
(``usb`` or ``bluetooth``), which sets this transport's ``link`` and Read/Write limits; 0x99 announces the close.
A reply is read by its length from the command table (:func:`nxt_proto.framing.expected_reply_length`), so a
reply split across TCP segments is still whole.
"""

from __future__ import annotations

import time

from nxt_proto.constants import NXT_SERVER_CLOSE, NXT_SERVER_LINK_QUERY, NXT_SERVER_PORT, TelegramType
from nxt_proto.framing import expected_reply_length

from ..errors import LinkError
from ._url import host_port
from .base import BLUETOOTH_LIMITS, USB_LIMITS, SocketStreamMixin, Transport

__all__ = ["NxtServerTransport", "transport_class"]

_LINK_TYPES = {"usb": USB_LIMITS, "bluetooth": BLUETOOTH_LIMITS}


class NxtServerTransport(SocketStreamMixin, Transport):
    def __init__(self, url: str, connect_timeout_s: float = 5.0):
        super().__init__(url)
        self.address = host_port(url, "nxt-server", NXT_SERVER_PORT)
        self._connect_tcp(self.address, connect_timeout_s,
                          "is nxt-server or `nxt-hil emulate --nxt-server ...` running?")
        self._buf = bytearray()
        self._recent = b""
        try:
            self.link = self._query_link_type(time.monotonic() + connect_timeout_s)
        except BaseException:
            self._sock.close()
            raise
        self.max_read, self.max_write = _LINK_TYPES[self.link]

    def _query_link_type(self, deadline: float) -> str:
        self._sock.sendall(bytes((NXT_SERVER_LINK_QUERY,)))
        answer = b""
        while time.monotonic() < deadline:
            answer += self._recv(deadline - time.monotonic())
            text = answer.decode("ascii", "replace")
            if text in _LINK_TYPES:
                return text
            if not any(name.startswith(text) for name in _LINK_TYPES):
                break
        raise LinkError(f"{self.url}: answered the link-type query 0x98 with {answer!r}, not 'usb' or 'bluetooth'"
                        " (not an nxt-server?)", self.url)

    def _recv(self, timeout_s: float) -> bytes:
        data = self._raw_read(timeout_s)
        if data:
            self._recent = (self._recent + data)[-256:]
        return data

    def _eof(self):
        from ..errors import LinkClosed

        return LinkClosed(f"{self.url}: the server closed the connection{self._peer_said()}", self.url)

    def _write(self, telegram: bytes) -> None:
        self._drain()
        self._raw_write(telegram)

    def _read_reply(self, opcode: int, bounds: tuple[int, int], deadline: float) -> bytes | None:
        buf = self._buf
        while True:
            # skip to "02 opcode": anything before is stale or noise
            while buf and (buf[0] != TelegramType.REPLY or (len(buf) > 1 and buf[1] != opcode)):
                del buf[0]
                self.dropped_replies += 1
            need = expected_reply_length(bytes(buf[:max(len(buf), 3)])) if len(buf) >= 3 else None
            if need is not None and need <= len(buf):
                reply = bytes(buf[:need])
                del buf[:need]
                return reply
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            buf += self._recv(remaining)

    def _drain(self) -> None:
        while self._recv(0.0):
            pass
        self._buf.clear()

    def _close(self) -> None:
        try:
            self._sock.sendall(bytes((NXT_SERVER_CLOSE,)))
        except OSError:
            pass
        self._sock.close()


transport_class = NxtServerTransport
