"""Human-readable description of a telegram (used by ``nxt-hil decode`` and traces)."""

from __future__ import annotations

from .codec import REPLIES, decode_request
from .commands import COMMANDS
from .status import ProtocolError, meaning


def describe(telegram: bytes) -> str:
    """One line naming the command and every field, e.g. ``request SetOutputState(port=0, power=75, …)``.

    Never raises: bytes that are no valid telegram are described as such.
    """
    if not telegram:
        return "empty telegram"
    if telegram[0] == 0x02:
        if len(telegram) < 3:
            return f"truncated reply {telegram.hex()}"
        op, status = telegram[1], telegram[2]
        cmd = COMMANDS.get((op >= 0x80, op))
        if cmd is None:
            return f"reply to unknown opcode 0x{op:02X}, status 0x{status:02X} ({meaning(status)})"
        head = f"reply {cmd.name} status 0x{status:02X} ({meaning(status)})"
        try:
            msg = tuple.__new__(REPLIES[cmd], REPLIES[cmd]._layout.decode(telegram))
        except ProtocolError as exc:
            return f"{head}; payload not decodable: {exc}"
        return f"{head}: {msg!r}"
    try:
        req = decode_request(telegram)
    except ProtocolError as exc:
        return f"not a valid request ({exc}): {telegram.hex()}"
    kind = "request" if req.reply_wanted else "request (no reply)"
    return f"{kind} {req.message!r}"
