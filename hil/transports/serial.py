"""``serial://PATH``: a serial device with Bluetooth framing — /dev/rfcomm0, COM5, /dev/tty.NXT-DevB-1, or the
emulator's pty (``nxt-hil emulate --pty``).  Opened with pyserial's ``serial_for_url``.

URL forms: ``serial:///dev/rfcomm0`` (absolute path: three slashes), ``serial://COM5``; ``?baudrate=N`` is passed
on (the RFCOMM link ignores it).
"""

from __future__ import annotations

import select

import serial as pyserial

from ..errors import DeviceNotFound, LinkClosed
from ._url import after_scheme, query
from .base import FramedStreamTransport

__all__ = ["SerialTransport", "transport_class", "WRITE_TIMEOUT_S"]

#: how long a write may wait for a device that takes no data (then the link counts as failed and is closed)
WRITE_TIMEOUT_S = 5.0


class SerialTransport(FramedStreamTransport):
    link = "bluetooth"

    def __init__(self, url: str, baudrate: int | None = None, **serial_kw):
        super().__init__(url)
        self.path = after_scheme(url)
        if not self.path:
            raise DeviceNotFound(f"{url!r}: no device; use serial:///dev/rfcomm0 or serial://COM5", url)
        baud = baudrate or int(query(url).get("baudrate", 115200))
        try:
            serial_kw.setdefault("write_timeout", WRITE_TIMEOUT_S)
            self._port = pyserial.serial_for_url(self.path, baudrate=baud, timeout=0, **serial_kw)
        except (pyserial.SerialException, OSError, ValueError) as exc:
            raise DeviceNotFound(
                f"{url}: cannot open {self.path}: {exc} (paired and bound? on Linux `sudo rfcomm bind 0 "
                "<address>` creates /dev/rfcomm0; the emulator prints its pty path)", url) from exc
        # The port stays non-blocking (timeout 0): setting pyserial's timeout reconfigures the port (tcsetattr) each
        # time, so where the port has a file descriptor the wait for a reply is a select() on it.
        try:
            self._fd: int | None = self._port.fileno()
        except Exception:  # noqa: BLE001 — Windows, URL handlers (loop://, rfc2217://): pyserial waits instead
            self._fd = None

    def _raw_write(self, data: bytes) -> None:
        try:
            self._port.write(data)  # blocks until the kernel has it; no tcdrain: the reply is the acknowledgement
        except pyserial.SerialTimeoutException:
            self._closed = True  # part of the frame may be out: a torn stream is closed, not reused
            self._port.close()
            raise LinkClosed(f"{self.url}: the device has not taken the request for "
                             f"{self._port.write_timeout:g} s; link closed", self.url) from None
        except pyserial.SerialException as exc:
            raise LinkClosed(f"{self.url}: write failed: {exc}", self.url) from exc

    def _raw_read(self, timeout_s: float) -> bytes:
        port = self._port
        try:
            waiting = port.in_waiting
            if not waiting:
                if timeout_s <= 0:
                    return b""
                if self._fd is None:
                    port.timeout = timeout_s
                    try:
                        return port.read(max(1, port.in_waiting))
                    finally:
                        port.timeout = 0
                if not select.select([self._fd], [], [], timeout_s)[0]:
                    return b""
                waiting = port.in_waiting  # 0 after a readable select: the device went away (pyserial raises)
            return port.read(max(1, waiting))
        except pyserial.SerialException as exc:
            # pyserial's "device reports readiness to read but returned no data": the device went away
            raise LinkClosed(f"{self.url}: read failed: {exc}", self.url) from exc

    def _close(self) -> None:
        self._port.close()


transport_class = SerialTransport
