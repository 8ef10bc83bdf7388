"""Errors of the links between the host and a brick (real or emulated).

Every error names the link (its URL) and, where there is one, the request (command name and opcode), so a message
read in a CI log says what was asked of which brick and what went wrong.  They derive from
:class:`nxt_proto.status.NXTError`, the base of everything this project raises about the NXT protocol.
"""

from __future__ import annotations

from nxt_proto.commands import COMMANDS
from nxt_proto.status import NXTError

__all__ = ["LinkError", "LinkTimeout", "LinkClosed", "DeviceNotFound", "UsbAccessError", "describe_request"]


def describe_request(telegram: bytes) -> str:
    """``GetFirmwareVersion (system opcode 0x88)`` for a request telegram; tolerant of junk."""
    if len(telegram) < 2:
        return f"telegram {telegram.hex()!r}"
    system = bool(telegram[0] & 0x01)
    cmd = COMMANDS.get((system, telegram[1]))
    kind = "system" if system else "direct"
    name = cmd.name if cmd is not None else "unknown command"
    return f"{name} ({kind} opcode 0x{telegram[1]:02X})"


class LinkError(NXTError):
    """The link to the brick failed (not a status the brick answered: see :class:`nxt_proto.status.StatusError`)."""

    def __init__(self, message: str, url: str | None = None):
        self.url = url
        super().__init__(message)


class LinkTimeout(LinkError, TimeoutError):
    """No reply to a request within its timeout.  The transport has resynchronised: the next request is safe."""

    def __init__(self, telegram: bytes, url: str, timeout_s: float, waited_s: float | None = None):
        self.telegram = bytes(telegram)
        self.opcode = telegram[1] if len(telegram) > 1 else None
        self.timeout_s = timeout_s
        self.waited_s = timeout_s if waited_s is None else waited_s
        super().__init__(
            f"no reply to {describe_request(telegram)} on {url} after {self.waited_s:.3f} s "
            f"(timeout {timeout_s:.3f} s)", url)


class LinkClosed(LinkError, ConnectionError):
    """The link is closed: by us (``close()``) or by the other end (brick unplugged, server gone, busy endpoint)."""


class DeviceNotFound(LinkError):
    """No brick answers at this URL (none plugged in, wrong serial number or address, nothing listening)."""


class UsbAccessError(LinkError):
    """A brick is there but cannot be used: no libusb, no permission, or another program holds it."""
