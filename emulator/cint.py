"""C integer arithmetic of the NXT firmware (ARM, 32-bit ints): truncating division and fixed-width wraps.

Python's ``//`` floors and its ints never wrap; the firmware's regulator, ramps and IO-map fields do both the C
way, so the Output and Input modules share these helpers.
"""

from __future__ import annotations


def cdiv(a: int, b: int) -> int:
    """C integer division: truncates toward zero (Python's ``//`` floors).

    Division by zero yields 0 — what the ARM EABI division helper of the NXT's compiler returns; the
    firmware divides by ``SetSpeed − TargetSpeed`` in its ramps, which can be 0 (e.g. a ramp to power 10).
    """
    if b == 0:
        return 0
    q = (a if a >= 0 else -a) // (b if b >= 0 else -b)
    return q if (a >= 0) == (b >= 0) else -q


def s8(x: int) -> int:
    x &= 0xFF
    return x - 0x100 if x & 0x80 else x


def s16(x: int) -> int:
    x &= 0xFFFF
    return x - 0x10000 if x & 0x8000 else x


def s32(x: int) -> int:
    x &= 0xFFFFFFFF
    return x - 0x100000000 if x & 0x80000000 else x
