"""The display module's IO map: Display.mod, with the 100×64 screen at offset 119 (reference §3).

Layout of the firmware's IOMAPDISPLAY: pointers and masks (offsets 0–107), StatusIcons[4], StepIcons[5], Flags,
TextLinesCenterFlags, then ``Normal[8][100]`` at 119 (the screen nxt-python's ``nxt-screenshot`` reads) and
``Popup[8][100]`` at 919 — 1719 bytes.  The screen is blank (all zero) unless something writes it.
"""

from __future__ import annotations

from nxt_proto.iomap import DISPLAY_HEIGHT as HEIGHT
from nxt_proto.iomap import DISPLAY_SCREEN_BYTES as SCREEN_BYTES
from nxt_proto.iomap import DISPLAY_SCREEN_OFFSET as SCREEN_OFFSET
from nxt_proto.iomap import DISPLAY_WIDTH as WIDTH

__all__ = ["Display", "SCREEN_OFFSET", "SCREEN_BYTES", "WIDTH", "HEIGHT"]

#: Normal[8][100] at SCREEN_OFFSET, then Popup[8][100]
IOMAP_SIZE = SCREEN_OFFSET + 2 * SCREEN_BYTES


class Display:
    iomap_size = IOMAP_SIZE

    def __init__(self) -> None:
        self.iomap = bytearray(IOMAP_SIZE)

    def tick(self, now_ms: int) -> None:
        pass

    def read_iomap(self, offset: int, count: int) -> bytes:
        return bytes(self.iomap[offset:offset + count])

    def write_iomap(self, offset: int, data: bytes) -> None:
        self.iomap[offset:offset + len(data)] = data

    def pixel(self, x: int, y: int) -> bool:
        """Pixel (x 0..99 left→right, y 0..63 top→bottom): byte row y//8, bit y%8."""
        return bool(self.iomap[SCREEN_OFFSET + (y // 8) * WIDTH + x] >> (y % 8) & 1)

    def set_pixel(self, x: int, y: int, on: bool = True) -> None:
        i = SCREEN_OFFSET + (y // 8) * WIDTH + x
        if on:
            self.iomap[i] |= 1 << (y % 8)
        else:
            self.iomap[i] &= ~(1 << (y % 8)) & 0xFF

    def clear(self) -> None:
        self.iomap[SCREEN_OFFSET:SCREEN_OFFSET + SCREEN_BYTES] = bytes(SCREEN_BYTES)
