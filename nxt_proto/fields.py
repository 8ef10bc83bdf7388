"""Field building blocks of the command table: construct types plus the ranges a builder must respect.

A :class:`FieldSpec` pairs a construct definition (the byte layout) with the values a client may legally build
(``allowed``) and a short doc with the unit.  The construct is the single source of the layout; ranges only
guard building.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import construct as cs

from .status import ProtocolError


class AsciiZ(cs.Adapter):
    """A fixed-size ASCII field, NUL-terminated and NUL-padded (§1).

    Parsing stops at the first NUL and never fails (bytes ≥ 0x80 decode as Latin-1 so that a loader can answer
    "illegal file name" instead of the parser crashing).  Building requires ASCII and room for the NUL unless
    ``terminated=False`` (e.g. the 15-byte name of GetDeviceInfo, which may be full).
    """

    def __init__(self, size: int, terminated: bool = True):
        super().__init__(cs.Bytes(size))
        self.size = size
        self.terminated = terminated
        self.max_chars = size - 1 if terminated else size

    def _decode(self, obj: bytes, context: Any, path: str) -> str:
        return obj.split(b"\0", 1)[0].decode("latin-1")

    def _encode(self, obj: str, context: Any, path: str) -> bytes:
        raw = obj.encode("ascii")
        if len(raw) > self.max_chars:
            raise cs.StringError(f"string of {len(raw)} characters does not fit {self.max_chars}", path=path)
        return raw.ljust(self.size, b"\0")


def computed_length(of: str, width: cs.Construct = cs.Int8ul) -> cs.Construct:
    """A length field the builder fills from the length of the field ``of``."""
    con = cs.Rebuild(width, cs.len_(getattr(cs.this, of)))
    con.length_of = of  # type: ignore[attr-defined]
    return con


def counted_bytes(count_field: str) -> cs.Construct:
    con = cs.Bytes(getattr(cs.this, count_field))
    con.count_field = count_field  # type: ignore[attr-defined]
    return con


@dataclass(frozen=True)
class FieldSpec:
    name: str
    con: cs.Construct
    #: Ranges (inclusive) a builder may use; None = the layout's natural range.
    allowed: tuple[tuple[int, int], ...] | None = None
    doc: str = ""
    #: Largest length in bytes (bytes fields) — building refuses more.
    max_len: int | None = None
    #: Bytes fields that must end with a NUL (mailbox messages).
    nul_terminated: bool = False
    #: A string field that is a find pattern (may contain ``*``).
    pattern: bool = False
    computed: bool = field(default=False)


def f(name: str, con: cs.Construct, doc: str = "", *, allowed=None, lo=None, hi=None, **kw) -> FieldSpec:
    if lo is not None or hi is not None:
        allowed = ((lo, hi),)
    elif allowed is not None:
        allowed = tuple((a, a) if isinstance(a, int) else tuple(a) for a in allowed)
    return FieldSpec(name, con, allowed, doc, computed=hasattr(con, "length_of"), **kw)


_NATURAL = {"B": (0, 0xFF), "b": (-0x80, 0x7F), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF),
            "I": (0, 0xFFFFFFFF), "i": (-0x80000000, 0x7FFFFFFF),
            "L": (0, 0xFFFFFFFF), "l": (-0x80000000, 0x7FFFFFFF)}


def natural_range(con: cs.Construct) -> tuple[int, int] | None:
    inner = con.subcon if isinstance(con, cs.Rebuild) else con
    if isinstance(inner, cs.FormatField):
        return _NATURAL[inner.fmtstr[-1]]
    return None


def _fmt_ranges(r: tuple[tuple[int, int], ...]) -> str:
    return ", ".join(f"{lo}" if lo == hi else f"{lo}..{hi}" for lo, hi in r)


def check_value(command: str, spec: FieldSpec, value: Any) -> None:
    """Raise ValueError naming the field and its allowed range if ``value`` may not be built."""
    name = f"{command}.{spec.name}"
    nat = natural_range(spec.con)
    if nat is not None:
        if not isinstance(value, int):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        ranges = spec.allowed or (nat,)
        if not any(lo <= value <= hi for lo, hi in ranges):
            raise ValueError(f"{name}={value} is out of range; allowed: {_fmt_ranges(ranges)}")
        return
    if isinstance(spec.con, AsciiZ):
        if not isinstance(value, str):
            raise ValueError(f"{name} must be a str, got {type(value).__name__}")
        if not value.isascii() or any(ord(c) < 0x20 or ord(c) == 0x7F for c in value):
            raise ValueError(f"{name}={value!r} must be printable ASCII")
        if not spec.pattern and "*" in value:
            raise ValueError(f"{name}={value!r} may not contain '*' (only find patterns may)")
        if len(value) > spec.con.max_chars:
            raise ValueError(f"{name}={value!r} is {len(value)} characters; allowed: 0..{spec.con.max_chars}")
        return
    if isinstance(spec.con, cs.Switch):
        if not isinstance(value, int) or not 0 <= value <= 0xFFFFFFFF:
            raise ValueError(f"{name}={value!r} must be an integer 0..4294967295")
        return
    if isinstance(spec.con, cs.Array):
        if len(value) != spec.con.count:
            raise ValueError(f"{name} must have {spec.con.count} items, got {len(value)}")
        return
    # bytes
    if not isinstance(value, (bytes, bytearray)):
        raise ValueError(f"{name} must be bytes, got {type(value).__name__}")
    fixed = spec.con.length if isinstance(spec.con, cs.Bytes) and isinstance(spec.con.length, int) else None
    if fixed is not None and len(value) != fixed:
        raise ValueError(f"{name} must be exactly {fixed} bytes, got {len(value)}")
    if spec.max_len is not None and len(value) > spec.max_len:
        raise ValueError(f"{name} is {len(value)} bytes; allowed: 0..{spec.max_len}")
    if spec.nul_terminated and (len(value) == 0 or value[-1] != 0):
        raise ValueError(f"{name} must end with a NUL byte")


def as_protocol_error(exc: Exception, what: str) -> ProtocolError:
    return ProtocolError(f"cannot decode {what}: {exc}")
