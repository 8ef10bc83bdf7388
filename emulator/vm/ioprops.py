"""SETIN/GETIN/SETOUT/GETOUT: the IO properties of the spec's appendix, on the Input and Output modules' own fields.

The firmware resolves ``port × fields-per-port + property`` into a table of pointers into the Input and Output IO
maps (IO_PTRS_IN/IO_PTRS_OUT, 6 input and 15 output properties per port), so a program writes exactly the fields
SetInputMode/SetOutputState and WriteIOMap write, and a motor command acts through the update flags at the next
1 ms pass.  Writes to fields the output driver owns (TachoCount, BlockTachoCount, RotationCount, ActualSpeed,
Overload) are dropped: the firmware overwrites them on its next pass.  An index past a port's properties reaches
the next port's (the firmware does not check the property, only that the index stays inside the table); beyond
the table the instruction is illegal (ERR_INSTR).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .dataspace import TypeCode, store_of
from .errors import FaultCode, VmFault
from .opcodes import INPUT_PROPERTIES, OUTPUT_PROPERTIES

__all__ = ["INPUT_FIELDS", "OUTPUT_FIELDS", "in_entry", "out_entry", "get_in", "set_in", "get_out", "set_out",
           "out_writes", "ports_of"]

T = TypeCode
#: input property id → (attribute of the Input module's port record, type in the IO map)
INPUT_FIELDS: tuple[tuple[str, TypeCode], ...] = (
    ("type", T.UBYTE), ("mode", T.UBYTE), ("ad_raw", T.UWORD), ("sensor_raw", T.UWORD),
    ("sensor_value", T.SWORD), ("invalid", T.UBYTE),
)
#: output property id → (attribute of the Output module's port record, type, writable by a program)
OUTPUT_FIELDS: tuple[tuple[str, TypeCode, bool], ...] = (
    ("flags", T.UBYTE, True), ("mode", T.UBYTE, True), ("speed", T.SBYTE, True),
    ("actual_speed", T.SBYTE, False), ("tacho", T.SLONG, False), ("tacho_limit", T.ULONG, True),
    ("run_state_io", T.UBYTE, True), ("turn", T.SBYTE, True), ("reg_mode", T.UBYTE, True),
    ("overloaded", T.UBYTE, False), ("reg_p_io", T.UBYTE, True), ("reg_i_io", T.UBYTE, True),
    ("reg_d_io", T.UBYTE, True), ("block", T.SLONG, False), ("rotation", T.SLONG, False),
)
assert len(INPUT_FIELDS) == len(INPUT_PROPERTIES) and len(OUTPUT_FIELDS) == len(OUTPUT_PROPERTIES)
IN_FPP, OUT_FPP = len(INPUT_FIELDS), len(OUTPUT_FIELDS)
NO_OF_INPUTS, NO_OF_OUTPUTS = 4, 3
#: SETOUT's multi-port values (NBC OUT_AB … OUT_ABC)
_PORT_SETS = {3: (0, 1), 4: (0, 2), 5: (1, 2), 6: (0, 1, 2)}


IN_LIMIT, OUT_LIMIT = IN_FPP * NO_OF_INPUTS, OUT_FPP * NO_OF_OUTPUTS
#: table index (port × fields per port + property) → (port, attribute, store) — the firmware's IO_PTRS_IN
_IN_TABLE = tuple((p, name, store_of(code)) for p in range(NO_OF_INPUTS) for name, code in INPUT_FIELDS)
#: … → (port, attribute, store, writable) — IO_PTRS_OUT
_OUT_TABLE = tuple((p, name, store_of(code), writable) for p in range(NO_OF_OUTPUTS)
                   for name, code, writable in OUTPUT_FIELDS)


def in_entry(port: int, prop: int) -> tuple[int, str, Callable[[Any], Any]]:
    """(port, attribute of the Input module's port record, store) of ``prop`` at ``port``; ERR_INSTR beyond the
    table."""
    index = (port & 0xFFFFFFFF) * IN_FPP + prop
    if not 0 <= index < IN_LIMIT:
        raise VmFault(FaultCode.ERR_INSTR, f"input port {port} property {prop}: outside the IO property table")
    return _IN_TABLE[index]


def out_entry(port: int, prop: int) -> tuple[int, str, Callable[[Any], Any], bool]:
    """(port, attribute of the Output module's port record, store, writable by a program) of ``prop`` at
    ``port``; ERR_INSTR beyond the table."""
    index = (port & 0xFFFFFFFF) * OUT_FPP + prop
    if not 0 <= index < OUT_LIMIT:
        raise VmFault(FaultCode.ERR_INSTR, f"output port {port} property {prop}: outside the IO property table")
    return _OUT_TABLE[index]


def get_in(brick, port: int, prop: int) -> int:
    p, name, _ = in_entry(port, prop)
    return getattr(brick.input.port_record(p), name)


def set_in(brick, port: int, prop: int, value) -> None:
    p, name, store = in_entry(port, prop)
    setattr(brick.input.port_record(p), name, store(value))


def get_out(brick, port: int, prop: int) -> int:
    p, name, _, _ = out_entry(port, prop)
    return getattr(brick.output.port_record(p), name)


def set_out(brick, port: int, prop: int, value) -> None:
    if prop >= OUT_LIMIT:
        raise VmFault(FaultCode.ERR_INSTR, f"setout: output property {prop} outside the IO property table")
    p, name, store, writable = out_entry(port, prop)
    if writable:
        setattr(brick.output.port_record(p), name, store(value))


def out_writes(props: tuple[int, ...]) -> tuple[tuple[tuple[int, str, Callable[[Any], Any]], ...], ...] | None:
    """For a SETOUT of properties ``props`` (all of them a port's own, < 15), per port 0–2 the writes it makes:
    (index into ``props``, attribute, store) of each writable one, in order; None when a property reaches past
    its port's (then :func:`set_out`, one by one, decides — and may fault)."""
    if any(not 0 <= prop < OUT_FPP for prop in props):
        return None
    return tuple(tuple((k, name, store) for k, prop in enumerate(props)
                       for _p, name, store, writable in (_OUT_TABLE[port * OUT_FPP + prop],) if writable)
                 for port in range(NO_OF_OUTPUTS))


def ports_of(value, is_list: bool) -> tuple[int, ...]:
    """The ports a SETOUT addresses: a list of port numbers, or one value (0–2, or 3–6 for AB, AC, BC, ABC);
    anything else addresses no port (the firmware's no-op)."""
    if is_list:
        return tuple(int(x) for x in value if 0 <= int(x) < NO_OF_OUTPUTS)
    v = int(value) & 0xFFFFFFFF
    if v < NO_OF_OUTPUTS:
        return (v,)
    return _PORT_SETS.get(v, ())
