"""``tcp://HOST:PORT``: Bluetooth framing (2-byte LE length) over TCP — the emulator's ``--tcp`` endpoint."""

from __future__ import annotations

from ._url import host_port
from .base import FramedStreamTransport, SocketStreamMixin

__all__ = ["TcpTransport", "transport_class"]


class TcpTransport(SocketStreamMixin, FramedStreamTransport):
    link = "bluetooth"

    def __init__(self, url: str, connect_timeout_s: float = 5.0):
        super().__init__(url)
        self.address = host_port(url, "tcp")
        self._connect_tcp(self.address, connect_timeout_s, "is `nxt-hil emulate --tcp ...` running?")


transport_class = TcpTransport
