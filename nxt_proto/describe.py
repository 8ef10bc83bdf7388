"""Human-readable description of a telegram (used by ``nxt-hil decode`` and traces).

Sans-IO and table-driven: the command and its fields come from :mod:`nxt_proto.commands`; which fields are
enumerations is stated once, in :data:`FIELD_ENUMS`.  Enumerated values show their symbolic name with the number
kept visible — ``mode=MOTORON|BRAKE(3)``, ``run_state=RUNNING(32)``, ``port=A(0)`` — so a trace reads like the
reference and still matches the bytes.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag
from typing import Any

from .codec import REPLIES, decode_request
from .commands import COMMANDS, Command
from .constants import (
    SENSOR_MODE_MASK,
    SENSOR_SLOPE_MASK,
    InputPort,
    ModuleId,
    OutputMode,
    OutputPort,
    Property,
    RegulationMode,
    RunState,
    SensorMode,
    SensorType,
)
from .status import ProtocolError, meaning

__all__ = ["describe", "describe_field", "FIELD_ENUMS"]

#: Field name → its enumeration.  ``port`` is an output or an input port depending on the command; the table's
#: field description says which ("output port …" / "input port …"), see :func:`_port_enum`.
FIELD_ENUMS: dict[str, type[IntEnum] | type[IntFlag]] = {
    "port": OutputPort,
    "mode": OutputMode,
    "regulation_mode": RegulationMode,
    "run_state": RunState,
    "sensor_type": SensorType,
    "sensor_mode": SensorMode,
    "property": Property,
    "module_id": ModuleId,
}


def _port_enum(cmd: Command, reply: bool) -> type[IntEnum]:
    fields = cmd.reply_fields if reply else cmd.request_fields
    doc = next((spec.doc for spec in fields if spec.name == "port"), "")
    return InputPort if doc.startswith("input port") else OutputPort


def _named(enum: type[IntEnum], value: int) -> str | None:
    try:
        return enum(value).name
    except ValueError:
        return None


def _flags(enum: type[IntFlag], value: int) -> str:
    names = [m.name for m in enum if m.value and value & m.value == m.value]
    rest = value & ~sum(m.value for m in enum)
    if rest:
        names.append(f"0x{rest:X}")
    return "|".join(names) if names else _named(enum, 0) or "0"


def _sensor_mode(value: int) -> str:
    # §2: the high 3 bits are the mode, the low 5 bits the slope (a transition / period counter's threshold)
    mode, slope = value & SENSOR_MODE_MASK, value & SENSOR_SLOPE_MASK
    name = _named(SensorMode, mode) or f"0x{mode:02X}"
    return f"{name}+slope {slope}" if slope else name


def describe_field(name: str, value: Any, enum: type[IntEnum] | type[IntFlag] | None = None) -> str:
    """``value`` as ``NAME(number)`` when ``name`` is an enumerated field (``enum`` overrides the table), else its
    repr.  A number the enumeration does not know stays a plain number."""
    enum = enum if enum is not None else FIELD_ENUMS.get(name)
    if enum is None or not isinstance(value, int) or isinstance(value, bool):
        return repr(value)
    number = f"0x{value:08X}" if enum is ModuleId else str(value)
    if enum is SensorMode:
        label: str | None = _sensor_mode(value)
    elif issubclass(enum, IntFlag):
        label = _flags(enum, value)
    else:
        label = _named(enum, value)
    return f"{label}({number})" if label is not None else number


def _message(cmd: Command, msg: Any, reply: bool) -> str:
    port = _port_enum(cmd, reply)
    parts = ", ".join(f"{k}={describe_field(k, v, port if k == 'port' else None)}" for k, v in msg._asdict().items())
    return f"{type(msg).__name__}({parts})"


def describe(telegram: bytes) -> str:
    """One line naming the command and every field, e.g. ``request SetOutputState(port=A(0), power=75, …)``.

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
        return f"{head}: {_message(cmd, msg, reply=True)}"
    try:
        req = decode_request(telegram)
    except ProtocolError as exc:
        return f"not a valid request ({exc}): {telegram.hex()}"
    kind = "request" if req.reply_wanted else "request (no reply)"
    return f"{kind} {_message(req.command, req.message, reply=False)}"
