"""The command module: telegram bytes in, reply bytes (or nothing) out — dispatch by the nxt_proto table.

Type byte (reference §1): 0x00/0x01 run and reply; 0x80/0x81 run, reply suppressed; 0x02 (a reply) and any other
type are dropped silently.  Everything that the real firmware leaves undefined is answered cleanly here
(docs/deviations.md):

- unknown or reserved direct opcode (0x14–0x18, ≥ 0x22) → ``02 op BE`` (§2);
- system opcode without a handler → ``02 op 8A``, three bytes (§3, Emulator decision);
- telegram shorter than its command needs → direct: 0xC0, system: 0x8A, each with the reply's fixed payload
  zero-filled (§2, Emulator decision);
- a handler that raises → direct: 0xBF ("insane packet"), system: 0x8A, payload zero-filled; logged and counted
  in ``brick.stats["internal_errors"]`` — a code the firmware never returns, so a test can tell an emulator bug
  from a firmware answer.

Handler results: a reply message (status 0); ``None`` (status 0, fixed payload zero-filled — for the commands
whose reply has no fields); an ``int`` status (reply payload zero-filled); ``(status, reply_message)``;
``(status, None)`` → ``02 op status`` with no payload (LSGetStatus on a bad port, §2); or ``bytes``, a complete
reply telegram built by the handler.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

from nxt_proto import codec
from nxt_proto.codec import REPLIES, REQUESTS, Reply
from nxt_proto.commands import COMMANDS, Command
from nxt_proto.constants import (
    BT_EXTENDED_READ_MAX,
    BT_IOMAP_READ_MAX,
    BT_POLL_MAX,
    NO_REPLY_BIT,
    USB_IOMAP_READ_MAX,
    USB_POLL_MAX,
    USB_READ_MAX,
    TelegramType,
)
from nxt_proto.status import ProtocolError, Status

__all__ = ["Context", "CommandModule", "LinkLimits", "LINK_LIMITS", "UNKNOWN_DIRECT", "UNDEFINED_SYSTEM",
           "SHORT_DIRECT", "SHORT_SYSTEM", "INTERNAL_DIRECT", "INTERNAL_SYSTEM"]

log = logging.getLogger("emulator.command")

# Which status answers which failure is decided here, once; the codes themselves live in nxt_proto.status.
UNKNOWN_DIRECT = Status.UNKNOWN_OPCODE  #: §2: reserved/unknown direct opcode
UNDEFINED_SYSTEM = Status.UNDEFINED_ERROR  #: §3 Emulator decision: system opcode without a handler
SHORT_DIRECT = Status.OUT_OF_RANGE  #: §2 Emulator decision: short telegram
SHORT_SYSTEM = Status.UNDEFINED_ERROR  #: our decision for short system telegrams (no loader code says "too short")
INTERNAL_DIRECT = Status.INSANE_PACKET  #: our decision: a handler raised (the firmware never returns 0xBF)
INTERNAL_SYSTEM = Status.UNDEFINED_ERROR

_REPLY = int(TelegramType.REPLY)
_DIRECT_NO_REPLY = int(TelegramType.DIRECT_NO_REPLY)
_SYSTEM_NO_REPLY = int(TelegramType.SYSTEM_NO_REPLY)
_SYSTEM_BIT = int(TelegramType.SYSTEM)


@dataclass(frozen=True)
class LinkLimits:
    """Per-link sizes of §3: data bytes in one Read / ReadIOMap / PollCommand reply; USB-only commands."""

    read_max: int
    iomap_read_max: int
    poll_max: int
    usb: bool  #: Boot and BluetoothFactoryReset are accepted


#: "emu" (the in-process link) follows the USB rules — the brick's default link.  Over Bluetooth a Read may ask
#: any count ("extended read", §1): one reply of count + 6 bytes, bounded by the 16-bit length prefix.
LINK_LIMITS: dict[str, LinkLimits] = {
    "usb": LinkLimits(USB_READ_MAX, USB_IOMAP_READ_MAX, USB_POLL_MAX, True),
    "bluetooth": LinkLimits(BT_EXTENDED_READ_MAX, BT_IOMAP_READ_MAX, BT_POLL_MAX, False),
}
LINK_LIMITS["emu"] = LINK_LIMITS["usb"]


@dataclass(slots=True)
class Context:
    """What a handler knows about the request besides its fields."""

    link: str
    now_ms: int
    brick: Any

    @property
    def limits(self) -> LinkLimits:
        return LINK_LIMITS.get(self.link, LINK_LIMITS["usb"])


_new = tuple.__new__


class CommandModule:
    """Builds ``{Command: handler}`` from ``modules`` (every table command must have exactly one owner)."""

    def __init__(self, modules: list[Any], brick: Any = None) -> None:
        self.brick = brick
        self.handlers: dict[Command, Any] = {}
        owners: dict[Command, Any] = {}
        for cmd in COMMANDS.values():
            found = [m for m in modules if callable(getattr(m, cmd.name, None))]
            if len(found) > 1:
                names = ", ".join(type(m).__name__ for m in found)
                raise ValueError(f"command {cmd.name} (0x{cmd.opcode:02X}) has several owners: {names}")
            if found:
                owners[cmd] = found[0]
                self.handlers[cmd] = getattr(found[0], cmd.name)
        self.owners = owners
        self.missing = [cmd for cmd in COMMANDS.values() if cmd not in self.handlers]
        # (system, opcode) → (command, handler, request class, reply class) for one dict lookup per telegram
        self._fast: dict[tuple[bool, int], tuple[Command, Any, Any, Any]] = {
            key: (cmd, self.handlers.get(cmd), REQUESTS[cmd], REPLIES[cmd]) for key, cmd in COMMANDS.items()}
        self.stats: dict[str, int] = {"telegrams_in": 0, "replies_out": 0, "dropped": 0, "unknown_opcode": 0,
                                      "short": 0, "internal_errors": 0}

    def handle(self, telegram: bytes, link: str = "usb", now_ms: int = 0) -> bytes | None:
        """Run one request telegram; return the reply telegram, or None when none is sent (§1)."""
        stats = self.stats
        stats["telegrams_in"] += 1
        n = len(telegram)
        if n < 2:
            # Without an opcode there is nothing to answer to (Emulator decision: dropped).
            stats["dropped"] += 1
            return None
        ttype = telegram[0]
        if ttype > _SYSTEM_BIT and ttype != _DIRECT_NO_REPLY and ttype != _SYSTEM_NO_REPLY:
            stats["dropped"] += 1  # 0x02 replies and unknown types: silently dropped (§1)
            return None
        system = bool(ttype & _SYSTEM_BIT)
        reply_wanted = not ttype & NO_REPLY_BIT
        op = telegram[1]
        entry = self._fast.get((system, op))
        if entry is None or entry[1] is None:
            stats["unknown_opcode"] += 1
            if not reply_wanted:
                return None
            stats["replies_out"] += 1
            return bytes((_REPLY, op, UNDEFINED_SYSTEM if system else UNKNOWN_DIRECT))
        cmd, handler, req_cls, _ = entry
        try:
            # type and opcode are checked above: decode the fields straight from the table's layout
            msg = _new(req_cls, req_cls._layout.decode(telegram))
        except ProtocolError:
            stats["short"] += 1
            if not reply_wanted:
                return None
            stats["replies_out"] += 1
            return codec.error_reply(cmd, SHORT_SYSTEM if system else SHORT_DIRECT)
        ctx = Context(link, now_ms, self.brick)
        try:
            result = handler(msg, ctx)
            reply = self._reply(cmd, result) if reply_wanted else None
        except Exception:  # noqa: BLE001 — the brick must never go down on a handler bug
            stats["internal_errors"] += 1
            log.exception("internal error in %s (0x%02X) handling %s", cmd.name, op, telegram.hex(" "))
            if not reply_wanted:
                return None
            reply = codec.error_reply(cmd, INTERNAL_SYSTEM if system else INTERNAL_DIRECT)
        if reply is not None:
            stats["replies_out"] += 1
        return reply

    @staticmethod
    def _reply(cmd: Command, result: Any) -> bytes:
        if isinstance(result, Reply):
            return result.encode(0)
        if result is None:
            return codec.error_reply(cmd, 0)
        if isinstance(result, int):
            return codec.error_reply(cmd, result)
        if isinstance(result, tuple) and not isinstance(result, codec.Message):
            status, message = result
            if message is None:
                return bytes((_REPLY, cmd.opcode, status))
            return message.encode(status)
        if isinstance(result, (bytes, bytearray)):
            return bytes(result)
        return result.encode(0)
