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
from .constants import NO_REPLY_BIT, TelegramType
from .fields import AsciiZ, FieldSpec, check_value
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
    """One construct Struct compiled to a struct.Struct plus a variable tail (at most one, last)."""

    def __init__(self, command: Command, fields: tuple[FieldSpec, ...], header: str):
        self.command = command
        self.fields = fields
        self.names = [spec.name for spec in fields]
        self.construct = cs.Struct(*(spec.name / spec.con for spec in fields))
        self.fast = True
        self.tail: str | None = None  # None, "greedy" or the name of the count field
        self.tail_index = -1
        self.computed: list[tuple[int, int]] = []  # (index of length field, index of the field it measures)
        self.strings: list[int] = []
        self.arrays: list[tuple[int, int]] = []  # (index, count)
        fmt = header
        for i, spec in enumerate(fields):
            con = spec.con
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
            elif isinstance(con, cs.Array) and isinstance(con.subcon, cs.FormatField) and isinstance(con.count, int):
                fmt += f"{con.count}{con.subcon.fmtstr[-1]}"
                self.arrays.append((i, con.count))
            elif i == len(fields) - 1 and con is cs.GreedyBytes:
                self.tail, self.tail_index = "greedy", i
            elif i == len(fields) - 1 and hasattr(con, "count_field"):
                self.tail, self.tail_index = con.count_field, i
            else:
                self.fast = False
        self.struct = struct.Struct("<" + fmt)
        self.fixed_size = self.struct.size
        self.simple = not (self.computed or self.strings or self.arrays or self.tail)
        self.count_index = self.names.index(self.tail) if self.tail not in (None, "greedy") else -1

    # -- decoding -------------------------------------------------------------------------------------------
    def decode(self, data: bytes, offset: int) -> tuple:
        if not self.fast:
            try:
                obj = self.construct.parse(data[offset:])
            except cs.ConstructError as exc:
                raise ShortTelegramError(f"{self.command.name}: {exc}") from None
            return tuple(obj[n] for n in self.names)
        size = self.struct.size - offset
        if len(data) - offset < size:
            raise ShortTelegramError(
                f"{self.command.name}: {len(data) - offset} payload bytes, need {size}")
        values = self.struct.unpack_from(data, 0)[offset:] if offset else self.struct.unpack_from(data)
        if self.simple:
            return values
        values = list(values)
        if self.arrays:
            for i, count in self.arrays:
                values[i: i + count] = [list(values[i: i + count])]
        for i in self.strings:
            values[i] = values[i].split(b"\0", 1)[0].decode("latin-1")
        if self.tail is not None:
            rest = data[self.struct.size:]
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
    def encode(self, head: tuple, values: tuple) -> bytes:
        if not self.fast:
            try:
                return bytes(head) + self.construct.build(dict(zip(self.names, values)))
            except (cs.ConstructError, UnicodeError) as exc:
                raise ValueError(f"{self.command.name}: {exc}") from None
        if self.simple:
            return self.struct.pack(*head, *values)
        vals = list(values)
        for i, of in self.computed:
            vals[i] = len(vals[of])
        tail = b""
        if self.tail is not None:
            tail = vals.pop()
        for i in self.strings:
            vals[i] = vals[i].encode("ascii")
        if self.arrays:
            for i, _count in reversed(self.arrays):
                vals[i: i + 1] = list(vals[i])
        return self.struct.pack(*head, *vals) + tail


class Message(tuple):
    """Base of the generated message classes."""

    __slots__ = ()
    command: ClassVar[Command]
    _layout: ClassVar[_Layout]
    _fields: ClassVar[tuple[str, ...]]

    def validate(self) -> None:
        """Raise ValueError naming the first field whose value may not be built."""
        name = self.command.name
        for spec, value in zip(self._layout.fields, self):
            if spec.computed and value is None:
                continue
            check_value(name, spec, value)
        for i, of in self._layout.computed:
            if self[i] is not None and self[i] != len(self[of]):
                raise ValueError(f"{name}.{self._fields[i]}={self[i]} does not match len({self._fields[of]})"
                                 f"={len(self[of])}")


class Request(Message):
    __slots__ = ()

    def encode(self, reply: bool = True, validate: bool = True) -> bytes:
        """The telegram bytes; ``reply=False`` sets the no-reply bit. Validation runs before any byte exists."""
        if validate:
            self.validate()
        cmd = self.command
        ttype = (TelegramType.SYSTEM if cmd.system else TelegramType.DIRECT) | (0 if reply else NO_REPLY_BIT)
        return self._layout.encode((ttype, cmd.opcode), self)


class Reply(Message):
    __slots__ = ()

    def encode(self, status: int = 0) -> bytes:
        """The reply telegram ``02 op status payload`` (used by the emulator)."""
        return self._layout.encode((TelegramType.REPLY, self.command.opcode, status), self)


def _make(cmd: Command, kind: str) -> type[Message]:
    fields = cmd.request_fields if kind == "request" else cmd.reply_fields
    names = [spec.name for spec in fields]
    base = namedtuple(cmd.name, names, defaults=[None] * len(names) if fields else None)
    header = "BB" if kind == "request" else "BBB"
    layout = _Layout(cmd, fields, header)
    doc_lines = [cmd.doc, "", "Fields:"] + [f"  {s.name}: {s.doc}" for s in fields]
    ns: dict[str, Any] = {"__slots__": (), "command": cmd, "_layout": layout, "__doc__": "\n".join(doc_lines)}
    cls_name = cmd.name if kind == "request" else cmd.name + "Reply"
    cls = type(cls_name, (base, Request if kind == "request" else Reply), ns)
    cls.__module__ = __name__
    for i, spec in enumerate(fields):
        setattr(cls, spec.name, property(operator.itemgetter(i), doc=spec.doc))
    if not fields:
        cls.__new__ = lambda c: tuple.__new__(c, ())  # type: ignore[method-assign]
    else:
        required = [spec.name for spec in fields if not spec.computed]
        base_new = base.__new__

        computed = layout.computed

        def __new__(c, *args, __base_new=base_new, __required=required, __computed=computed, **kwargs):
            obj = __base_new(c, *args, **kwargs)
            missing = [n for n in __required if getattr(obj, n) is None]
            if missing:
                raise TypeError(f"{c.__name__}() missing field(s): {', '.join(missing)}")
            if __computed and any(obj[i] is None for i, _ in __computed):
                values = list(obj)
                for i, of in __computed:
                    if values[i] is None:
                        values[i] = len(values[of])
                obj = tuple.__new__(c, values)
            return obj

        cls.__new__ = __new__  # type: ignore[method-assign]
        # decoding bypasses the checks
        cls._from_tuple = classmethod(lambda c, t: tuple.__new__(c, t))  # type: ignore[attr-defined]
    if not fields:
        cls._from_tuple = classmethod(lambda c, t: tuple.__new__(c, ()))  # type: ignore[attr-defined]
    return cls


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
    if ttype not in (0x00, 0x01, 0x80, 0x81):
        raise ProtocolError(f"byte 0 is 0x{ttype:02X}, not a request type (0x00, 0x01, 0x80, 0x81)")
    system = bool(ttype & 0x01)
    cmd = COMMANDS.get((system, data[1]))
    if cmd is None:
        raise UnknownCommandError(system, data[1])
    cls = REQUESTS[cmd]
    return DecodedRequest(ttype, cmd, cls._from_tuple(cls._layout.decode(data, 2)))  # type: ignore[attr-defined]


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
            payload = cls._from_tuple(cls._layout.decode(data, 3))  # type: ignore[attr-defined]
        except ProtocolError:
            payload = None
        raise error_for(status, cmd.opcode, cmd.name, payload)
    return cls._from_tuple(cls._layout.decode(data, 3))  # type: ignore[attr-defined]


def error_reply(cmd: Command, status: int, payload: bool = True) -> bytes:
    """``02 op status`` followed by the reply's fixed payload zero-filled (or nothing with ``payload=False``)."""
    head = bytes((TelegramType.REPLY, cmd.opcode, status))
    if not payload:
        return head
    layout = REPLIES[cmd]._layout
    return head + bytes(layout.fixed_size - 3 if layout.fast else 0)
