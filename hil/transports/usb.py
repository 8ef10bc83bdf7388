"""``usb://`` (the first brick found) or ``usb://SERIAL`` (the brick whose serial number — its Bluetooth address,
12 hex digits, colons allowed, any case — matches): pyusb on endpoints 0x01 (bulk OUT) and 0x82 (bulk IN).

One bulk transfer of ≤ 64 bytes is one telegram (reference §1); a reply longer than one packet is reassembled by
its length from the command table.  ``backend=`` selects a pyusb backend (e.g. ``emulator.usb.backend_for(brick)``);
without it pyusb picks libusb — or the virtual brick inside ``emulator.usb.plug()``.
"""

from __future__ import annotations

import errno
import math
import re
import time

from nxt_proto.constants import (
    MAX_TELEGRAM_USB,
    SAMBA_PRODUCT_ID,
    SAMBA_VENDOR_ID,
    USB_EP_IN,
    USB_EP_OUT,
    USB_PRODUCT_ID,
    USB_VENDOR_ID,
    TelegramType,
)
from nxt_proto.framing import check_usb_request, expected_reply_length

from ..errors import DeviceNotFound, LinkClosed, LinkError, LinkTimeout, UsbAccessError
from ._url import after_scheme
from .base import USB_LIMITS, Transport

__all__ = ["UsbTransport", "transport_class", "UDEV_RULE", "normalize_serial"]

UDEV_RULE = ('SUBSYSTEM=="usb", ATTRS{idVendor}=="0694", ATTRS{idProduct}=="0002", MODE="0660", '
             'GROUP="plugdev", TAG+="uaccess"')
_PERMISSION_HINT = (
    "no permission to open the NXT's USB device. On Linux install a udev rule, e.g. in "
    "/etc/udev/rules.d/70-lego-nxt.rules:\n    " + UDEV_RULE + "\nthen `sudo udevadm control --reload-rules`, "
    "re-plug the brick and make sure you are in the plugdev group")
_NO_BACKEND_HINT = (
    "pyusb found no USB backend library: install libusb-1.0 (Debian/Ubuntu: `sudo apt install libusb-1.0-0`, "
    "macOS: `brew install libusb`, Windows: put libusb-1.0.dll next to Python or use the libusb-package wheel)")
_BUSY_HINT = ("the brick is busy: another program (NXT-G, BricxCC, nxt-python, an earlier test process) has "
              "claimed its USB interface — close it, or re-plug the brick")
_WRITE_TIMEOUT_MS = 1000


def normalize_serial(text: str) -> str:
    return re.sub(r"[:\-]", "", text).upper()


class UsbTransport(Transport):
    link = "usb"
    max_read, max_write = USB_LIMITS

    def __init__(self, url: str, backend=None):
        super().__init__(url)
        import usb.core
        import usb.util

        self._usb = usb
        wanted = normalize_serial(after_scheme(url))
        try:
            found = list(usb.core.find(find_all=True, idVendor=USB_VENDOR_ID, idProduct=USB_PRODUCT_ID,
                                       backend=backend))
        except usb.core.NoBackendError:
            raise UsbAccessError(f"{url}: {_NO_BACKEND_HINT}", url) from None
        self._dev = self._pick(found, wanted, backend)
        self.serial_number = self._serial(self._dev)
        self._open()

    def _serial(self, dev) -> str:
        try:
            return normalize_serial(dev.serial_number or "")
        except ValueError as exc:  # pyusb: "The device has no langid (permission issue, ...)"
            raise UsbAccessError(f"{self.url}: {_PERMISSION_HINT} ({exc})", self.url) from None
        except self._usb.core.USBError as exc:
            raise self._access_error(exc) from None

    def _pick(self, found, wanted: str, backend):
        if found and not wanted:
            return found[0]
        serials = [self._serial(dev) for dev in found]
        for dev, serial in zip(found, serials):
            if serial == wanted:
                return dev
        what = f"no NXT with serial number {wanted}" if wanted else "no NXT brick"
        seen = f"; found NXTs with serial numbers {', '.join(serials)}" if serials else "; no NXT (0694:0002) found"
        try:
            samba = self._usb.core.find(idVendor=SAMBA_VENDOR_ID, idProduct=SAMBA_PRODUCT_ID, backend=backend)
        except self._usb.core.USBError:
            samba = None
        if samba is not None:
            seen += ("; a device in SAM-BA (firmware update) mode, 03EB:6124, is present: the brick is ticking "
                     "and needs its firmware flashed before it can be used")
        else:
            seen += " (plugged in and switched on? a brick ticking in SAM-BA mode appears as 03EB:6124)"
        raise DeviceNotFound(f"{self.url}: {what}{seen}", self.url)

    def _access_error(self, exc) -> LinkError:
        code = getattr(exc, "errno", None)
        if code == errno.EACCES:
            return UsbAccessError(f"{self.url}: {_PERMISSION_HINT} ({exc})", self.url)
        if code == errno.EBUSY:
            return UsbAccessError(f"{self.url}: {_BUSY_HINT} ({exc})", self.url)
        if code in (errno.ENODEV, errno.ENOENT):
            return LinkClosed(f"{self.url}: the brick went away (unplugged or switched off): {exc}", self.url)
        return UsbAccessError(f"{self.url}: USB error: {exc}", self.url)

    def _open(self) -> None:
        dev = self._dev
        try:
            dev.set_configuration()
            self._usb.util.claim_interface(dev, 0)
        except self._usb.core.USBError as exc:
            raise self._access_error(exc) from None

    # -- primitives ---------------------------------------------------------------------------------------------
    def _write(self, telegram: bytes) -> None:
        check_usb_request(telegram)
        try:
            self._dev.write(USB_EP_OUT, telegram, timeout=_WRITE_TIMEOUT_MS)
        except self._usb.core.USBTimeoutError:
            self._dirty = True
            raise LinkTimeout(telegram, self.url, _WRITE_TIMEOUT_MS / 1000) from None
        except self._usb.core.USBError as exc:
            raise self._access_error(exc) from None

    def _packet(self, deadline: float) -> bytes | None:
        ms = math.ceil((deadline - time.monotonic()) * 1000)
        if ms <= 0:
            return None
        try:
            return self._dev.read(USB_EP_IN, MAX_TELEGRAM_USB, timeout=ms).tobytes()
        except self._usb.core.USBTimeoutError:
            return None
        except self._usb.core.USBError as exc:
            raise self._access_error(exc) from None

    def _read_reply(self, opcode: int, bounds: tuple[int, int], deadline: float) -> bytes | None:
        while True:
            reply = self._packet(deadline)
            if reply is None:
                return None
            if len(reply) < 2 or reply[0] != TelegramType.REPLY or reply[1] != opcode:
                self.dropped_replies += 1
                continue
            while True:
                need = expected_reply_length(reply)
                if need is not None and need <= len(reply):
                    return reply[:need]
                more = self._packet(deadline)
                if more is None:
                    return None
                reply += more

    def _drain(self) -> None:
        for _ in range(64):
            if self._packet(time.monotonic() + 0.002) is None:
                return
            self.dropped_replies += 1

    def _close(self) -> None:
        try:
            self._usb.util.release_interface(self._dev, 0)
        except self._usb.core.USBError:
            pass
        self._usb.util.dispose_resources(self._dev)


transport_class = UsbTransport
