"""Encoding and decoding of telegrams, driven by the command table (sans-IO).

For every command the table's construct fields are turned into two message classes — ``SetOutputState`` (the
request) and ``SetOutputStateReply`` — light named tuples with units in their field docs.  The byte layouts come
from the construct definitions; for speed each layout is also derived once into a plain :mod:`struct` format so
the hot path never runs construct's interpreter (construct remains the reference: the tests check both agree).
"""

from __future__ import annotations

import operator
import re
import struct
from collections import namedtuple
from typing import Any, ClassVar, NamedTuple

import construct as cs

from .commands import BY_NAME, COMMANDS, Command
from .constants import NO_REPLY_BIT, REQUEST_TYPES, TelegramType
from .fields import AsciiZ, FieldSpec, check_value, natural_range
from .status import ProtocolError, error_for

__all__ = [
    "Message", "Request", "Reply", "DecodedRequest", "ShortTelegramError", "UnknownCommandError",
    "REQUESTS", "REPLIES", "request_class", "reply_class", "decode_request", "decode_reply",
    "encode_request", "error_reply", "reply_wanted", "command_of",
]


class ShortTelegramError(ProtocolError):
    """A telegram shorter than its command's layout needs."""


class UnknownCommandError(ProtocolError):
    """An opcode the command table does not define."""

    def __init__(self, system: bool, opcode: int):
        self.system = system
        self.opcode = opcode
        kind = "system" if system else "direct"
        super().__init__(f"unknown {kind} command opcode 0x{opcode:02X}")


_FMT_OF = re.compile(r"this\['(\w+)'\]")


class _Layout:
    """One construct Struct compiled to a struct.Struct plus a variable tail (at most one, last).

    ``header`` is the number of bytes before the fields (2 for requests ``type op``, 3 for replies).
    """

    def __init__(self, command: Command, fields: tuple[FieldSpec, ...], header: int):
        self.command = command
        self.fields = fields
        self.header = header
        self.names = [spec.name for spec in fields]
        self.construct = cs.Struct(*(spec.name / spec.con for spec in fields))
        self.fast = True
        self.tail: str | None = None  # None, "greedy" or the name of the count field
        self.computed: list[tuple[int, int]] = []  # (index of length field, index of the field it measures)
        self.strings: list[int] = []
        self.arrays: list[tuple[int, int]] = []  # (index, count)
        fmt = ""
        offsets: list[str] = []  # format before each field, to find a count field's byte offset
        for i, spec in enumerate(fields):
            con = spec.con
            offsets.append(fmt)
            if hasattr(con, "length_of"):
                fmt += con.subcon.fmtstr[-1]
                self.computed.append((i, self.names.index(con.length_of)))
            elif isinstance(con, cs.FormatField):
                fmt += con.fmtstr[-1]
            elif isinstance(con, AsciiZ):
                fmt += f"{con.size}s"
                self.strings.append(i)
            elif isinstance(con, cs.Bytes) and isinstance(con.length, int):
                fmt += f"{con.length}s"
            elif (isinstance(con, cs.Array) and isinstance(con.subcon, cs.FormatField)
                  and isinstance(con.count, int)):
                fmt += f"{con.count}{con.subcon.fmtstr[-1]}"
                self.arrays.append((i, con.count))
            elif i == len(fields) - 1 and con is cs.GreedyBytes:
                self.tail = "greedy"
            elif i == len(fields) - 1 and hasattr(con, "count_field"):
                self.tail = con.count_field
            else:
                self.fast = False
        assert len(self.arrays) <= 1, "one array per layout"
        self.body = struct.Struct("<" + fmt)
        #: Total bytes of the header and the fixed fields.
        self.fixed_size = header + self.body.size
        self.simple = self.fast and not (self.computed or self.strings or self.arrays or self.tail)
        self.count_index = self.names.index(self.tail) if self.tail not in (None, "greedy") else -1
        ci = self.count_index
        self.count_offset = header + struct.calcsize("<" + offsets[ci]) if ci >= 0 else 0
        self.count_width = struct.calcsize("<" + offsets[ci + 1]) - struct.calcsize("<" + offsets[ci]) if ci >= 0 else 0

    # -- decoding -------------------------------------------------------------------------------------------
    def decode(self, data: bytes) -> tuple:
        header = self.header
        if not self.fast:
            try:
                obj = self.construct.parse(data[header:])
            except cs.ConstructError as exc:
                raise ShortTelegramError(f"{self.command.name}: {exc}") from None
            return tuple(obj[n] for n in self.names)
        if len(data) < self.fixed_size:
            raise ShortTelegramError(
                f"{self.command.name}: {len(data) - header} payload bytes, need {self.body.size}")
        values = self.body.unpack_from(data, header)
        if self.simple:
            return values
        values = list(values)
        for i, count in self.arrays:
            values[i: i + count] = [list(values[i: i + count])]
        for i in self.strings:
            values[i] = values[i].split(b"\0", 1)[0].decode("latin-1")
        if self.tail is not None:
            rest = data[self.fixed_size:]
            if self.tail == "greedy":
                values.append(bytes(rest))
            else:
                count = values[self.count_index]
                if len(rest) < count:
                    raise ShortTelegramError(
                        f"{self.command.name}: {self.tail}={count} but only {len(rest)} data bytes follow")
                values.append(bytes(rest[:count]))
        return tuple(values)

    # -- encoding -------------------------------------------------------------------------------------------
    def encode(self, head: bytes, values: tuple) -> bytes:
        if self.simple:
            return head + self.body.pack(*values)
        if not self.fast:
            try:
                return head + self.construct.build(dict(zip(self.names, values)))
            except (cs.ConstructError, UnicodeError) as exc:
                raise ValueError(f"{self.command.name}: {exc}") from None
        vals = list(values)
        for i, of in self.computed:
            vals[i] = len(vals[of])
        tail = vals.pop() if self.tail is not None else b""
        for i in self.strings:
            vals[i] = vals[i].encode("ascii")
        for i, _count in self.arrays:
            vals[i: i + 1] = list(vals[i])
        return head + self.body.pack(*vals) + tail


class _Checks:
    """Validation plan of one message class: fast integer checks, the rest through check_value.

    Byte-sized fields check membership in a precomputed set of allowed values, wider ones a single range;
    anything unusual (an int subclass, a wrong type, a value out of range) falls through to ``check_value``,
    which raises the error naming the field and its range.
    """

    def __init__(self, command: Command, fields: tuple[FieldSpec, ...]):
        self.name = command.name
        self.sets: list[tuple[int, frozenset[int], FieldSpec]] = []
        self.ranges: list[tuple[int, int, int, FieldSpec]] = []
        self.others: list[tuple[int, FieldSpec]] = []
        for i, spec in enumerate(fields):
            nat = natural_range(spec.con)
            if nat is None or spec.computed:
                self.others.append((i, spec))
                continue
            ranges = spec.allowed or (nat,)
            if sum(hi - lo + 1 for lo, hi in ranges) <= 256:
                self.sets.append((i, frozenset(v for lo, hi in ranges for v in range(lo, hi + 1)), spec))
            elif len(ranges) == 1:
                self.ranges.append((i, ranges[0][0], ranges[0][1], spec))
            else:
                self.others.append((i, spec))

    def run(self, msg: tuple, layout: _Layout) -> None:
        for i, allowed, spec in self.sets:
            v = msg[i]
            if v.__class__ is not int or v not in allowed:
                check_value(self.name, spec, v)  # raises, or accepts an int subclass in range
        for i, lo, hi, spec in self.ranges:
            v = msg[i]
            if v.__class__ is not int or v < lo or v > hi:
                check_value(self.name, spec, v)
        for i, spec in self.others:
            if spec.computed and msg[i] is None:
                continue
            check_value(self.name, spec, msg[i])
        for i, of in layout.computed:
            if msg[i] is not None and msg[i] != len(msg[of]):
                raise ValueError(f"{self.name}.{layout.names[i]}={msg[i]} does not match "
                                 f"len({layout.names[of]})={len(msg[of])}")


class Message(tuple):
    """Base of the generated message classes."""

    __slots__ = ()
    command: ClassVar[Command]
    _layout: ClassVar[_Layout]
    _checks: ClassVar[_Checks]
    _fields: ClassVar[tuple[str, ...]]

    def validate(self) -> None:
        """Raise ValueError naming the first field whose value may not be built."""
        self._checks.run(self, self._layout)


class Request(Message):
    __slots__ = ()
    _head: ClassVar[bytes]
    _head_no_reply: ClassVar[bytes]

    def encode(self, reply: bool = True, validate: bool = True) -> bytes:
        """The telegram bytes; ``reply=False`` sets the no-reply bit. Validation runs before any byte exists."""
        if validate:
            self._checks.run(self, self._layout)
        return self._layout.encode(self._head if reply else self._head_no_reply, self)


class Reply(Message):
    __slots__ = ()
    _opcode: ClassVar[int]

    _head_ok: ClassVar[bytes]

    def encode(self, status: int = 0) -> bytes:
        """The reply telegram ``02 op status payload`` (used by the emulator)."""
        head = self._head_ok if status == 0 else bytes((TelegramType.REPLY, self._opcode, status))
        return self._layout.encode(head, self)


def _make(cmd: Command, kind: str) -> type[Message]:
    fields = cmd.request_fields if kind == "request" else cmd.reply_fields
    names = [spec.name for spec in fields]
    layout = _Layout(cmd, fields, 2 if kind == "request" else 3)
    # only classes with computed length fields need defaults (filled in by __new__)
    base = namedtuple(cmd.name, names, defaults=[None] * len(names) if layout.computed else None)
    doc_lines = [cmd.doc, "", "Fields:"] + [f"  {s.name}: {s.doc}" for s in fields]
    ns: dict[str, Any] = {"__slots__": (), "command": cmd, "_layout": layout, "_checks": _Checks(cmd, fields),
                          "__doc__": "\n".join(doc_lines), "_opcode": cmd.opcode}
    if kind == "request":
        ttype = TelegramType.SYSTEM if cmd.system else TelegramType.DIRECT
        ns["_head"] = bytes((ttype, cmd.opcode))
        ns["_head_no_reply"] = bytes((ttype | NO_REPLY_BIT, cmd.opcode))
    else:
        ns["_head_ok"] = bytes((TelegramType.REPLY, cmd.opcode, 0))
    cls_name = cmd.name if kind == "request" else cmd.name + "Reply"
    cls = type(cls_name, (base, Request if kind == "request" else Reply), ns)
    cls.__module__ = __name__
    for i, spec in enumerate(fields):
        setattr(cls, spec.name, property(operator.itemgetter(i), doc=spec.doc))
    if layout.computed:
        required = [spec.name for spec in fields if not spec.computed]
        base_new = base.__new__
        computed = layout.computed

        def __new__(c, *args, __base_new=base_new, __required=required, __computed=computed, **kwargs):
            obj = __base_new(c, *args, **kwargs)
            missing = [n for n in __required if getattr(obj, n) is None]
            if missing:
                raise TypeError(f"{c.__name__}() missing field(s): {', '.join(missing)}")
            if any(obj[i] is None for i, _ in __computed):
                values = list(obj)
                for i, of in __computed:
                    if values[i] is None:
                        values[i] = len(values[of])
                obj = tuple.__new__(c, values)
            return obj

        cls.__new__ = __new__  # type: ignore[method-assign]
    return cls


#: Decoding bypasses the constructors' checks: the bytes were what they were.
_new = tuple.__new__

#: Command → request class / reply class.
REQUESTS: dict[Command, type[Request]] = {}
REPLIES: dict[Command, type[Reply]] = {}
for _cmd in COMMANDS.values():
    REQUESTS[_cmd] = _make(_cmd, "request")  # type: ignore[assignment]
    REPLIES[_cmd] = _make(_cmd, "reply")  # type: ignore[assignment]
    globals()[_cmd.name] = REQUESTS[_cmd]
    globals()[_cmd.name + "Reply"] = REPLIES[_cmd]
    __all__ += [_cmd.name, _cmd.name + "Reply"]
del _cmd


def command_of(what: Command | type[Message] | Message | str) -> Command:
    if isinstance(what, Command):
        return what
    if isinstance(what, str):
        try:
            return BY_NAME[what]
        except KeyError:
            raise ValueError(f"unknown command name {what!r}") from None
    return what.command


def request_class(what) -> type[Request]:
    return REQUESTS[command_of(what)]


def reply_class(what) -> type[Reply]:
    return REPLIES[command_of(what)]


def encode_request(what, /, reply: bool = True, validate: bool = True, **fields: Any) -> bytes:
    """``encode_request("PlayTone", frequency_hz=440, duration_ms=200)`` → telegram bytes."""
    return REQUESTS[command_of(what)](**fields).encode(reply=reply, validate=validate)


def reply_wanted(telegram: bytes) -> bool:
    """True when a request telegram asks for a reply (type 0x00 or 0x01, §1)."""
    return len(telegram) > 0 and telegram[0] in (TelegramType.DIRECT, TelegramType.SYSTEM)


class DecodedRequest(NamedTuple):
    telegram_type: int
    command: Command
    message: Request

    @property
    def reply_wanted(self) -> bool:
        return not self.telegram_type & NO_REPLY_BIT


def decode_request(data: bytes) -> DecodedRequest:
    """Parse a request telegram (``type op fields…``).

    Raises :class:`ProtocolError` for a type byte that is not a request, :class:`UnknownCommandError` for an opcode
    the table lacks and :class:`ShortTelegramError` when the payload is shorter than the layout.  Extra bytes after
    a fixed layout are ignored, as the firmware ignores them.
    """
    if len(data) < 2:
        raise ShortTelegramError(f"telegram of {len(data)} byte(s); a request needs at least type and opcode")
    ttype = data[0]
    if ttype not in REQUEST_TYPES:
        raise ProtocolError(f"byte 0 is 0x{ttype:02X}, not a request type (0x00, 0x01, 0x80, 0x81)")
    system = bool(ttype & 0x01)
    cmd = COMMANDS.get((system, data[1]))
    if cmd is None:
        raise UnknownCommandError(system, data[1])
    cls = REQUESTS[cmd]
    return DecodedRequest(ttype, cmd, _new(cls, cls._layout.decode(data)))


def decode_reply(data: bytes, expect) -> Reply:
    """Parse a reply telegram ``02 op status payload`` for the command ``expect``.

    A non-zero status raises the status's exception (with the decoded payload in ``.reply`` when there is one);
    a wrong type byte or opcode raises :class:`ProtocolError`.
    """
    cmd = expect if isinstance(expect, Command) else command_of(expect)
    if len(data) < 3:
        raise ShortTelegramError(f"reply to {cmd.name} of {len(data)} byte(s); a reply needs at least 3")
    if data[0] != 0x02:
        raise ProtocolError(f"reply to {cmd.name}: byte 0 is 0x{data[0]:02X}, not the reply type 0x02")
    if data[1] != cmd.opcode:
        raise ProtocolError(f"reply to {cmd.name} (opcode 0x{cmd.opcode:02X}) carries opcode 0x{data[1]:02X}")
    cls = REPLIES[cmd]
    status = data[2]
    if status:
        try:
            payload = _new(cls, cls._layout.decode(data))
        except ProtocolError:
            payload = None
        raise error_for(status, cmd.opcode, cmd.name, payload)
    return _new(cls, cls._layout.decode(data))


def error_reply(cmd: Command, status: int, payload: bool = True) -> bytes:
    """``02 op status`` followed by the reply's fixed payload zero-filled (or nothing with ``payload=False``)."""
    head = bytes((TelegramType.REPLY, cmd.opcode, status))
    if not payload:
        return head
    layout = REPLIES[cmd]._layout
    return head + bytes(layout.fixed_size - 3 if layout.fast else 0)
