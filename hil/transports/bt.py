"""``bt://00:16:53:AB:CD:EF``: Bluetooth RFCOMM (channel 1, Serial Port Profile) through the standard library's
``socket.AF_BLUETOOTH``, with the Bluetooth 2-byte framing.  Available on Linux (BlueZ) and Windows with
Python ≥ 3.9; elsewhere use ``serial://`` on the system's serial device for the brick.
"""

from __future__ import annotations

import re
import socket

from ..errors import DeviceNotFound, LinkError
from ._url import after_scheme
from .base import FramedStreamTransport, SocketStreamMixin

__all__ = ["BluetoothTransport", "transport_class", "normalize_address"]

RFCOMM_CHANNEL = 1


def normalize_address(text: str) -> str:
    """``001653abcdef`` / ``00-16-53-ab-cd-ef`` / ``00:16:53:AB:CD:EF`` → ``00:16:53:AB:CD:EF``."""
    digits = re.sub(r"[:\-]", "", text).upper()
    if not re.fullmatch(r"[0-9A-F]{12}", digits):
        raise ValueError(f"{text!r} is not a Bluetooth address (12 hex digits)")
    return ":".join(digits[i: i + 2] for i in range(0, 12, 2))


class BluetoothTransport(SocketStreamMixin, FramedStreamTransport):
    link = "bluetooth"

    def __init__(self, url: str, channel: int = RFCOMM_CHANNEL, connect_timeout_s: float = 10.0):
        super().__init__(url)
        try:
            self.address = normalize_address(after_scheme(url))
        except ValueError as exc:
            raise LinkError(f"{url!r}: {exc}; expected bt://00:16:53:XX:XX:XX", url) from None
        family = getattr(socket, "AF_BLUETOOTH", None)
        proto = getattr(socket, "BTPROTO_RFCOMM", None)
        if family is None or proto is None:
            raise LinkError(
                f"{url}: this Python has no socket.AF_BLUETOOTH (macOS, or built without Bluetooth support); "
                "pair the brick and use its serial device instead: serial:///dev/tty.NXT-DevB-1, "
                "serial:///dev/rfcomm0 or serial://COM5", url)
        sock = socket.socket(family, socket.SOCK_STREAM, proto)
        sock.settimeout(connect_timeout_s)
        try:
            sock.connect((self.address, channel))
        except OSError as exc:
            sock.close()
            raise DeviceNotFound(f"{url}: cannot connect to {self.address} channel {channel}: {exc} "
                                 "(brick on, Bluetooth on and visible, paired with this host?)", url) from exc
        self._sock = sock


transport_class = BluetoothTransport
