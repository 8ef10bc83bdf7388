"""``tcp://HOST:PORT``: Bluetooth framing (2-byte LE length) over TCP — the emulator's ``--tcp`` endpoint."""

from __future__ import annotations

import socket

from ..errors import DeviceNotFound
from ._url import host_port
from .base import FramedStreamTransport, SocketStreamMixin

__all__ = ["TcpTransport", "transport_class"]


class TcpTransport(SocketStreamMixin, FramedStreamTransport):
    link = "bluetooth"

    def __init__(self, url: str, connect_timeout_s: float = 5.0):
        super().__init__(url)
        self.address = host_port(url, "tcp")
        try:
            self._sock = socket.create_connection(self.address, timeout=connect_timeout_s)
        except OSError as exc:
            raise DeviceNotFound(f"{url}: cannot connect to {self.address[0]}:{self.address[1]}: {exc} "
                                 "(is `nxt-hil emulate --tcp ...` running?)", url) from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


transport_class = TcpTransport
