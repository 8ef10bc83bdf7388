"""Latency models of the links between a host and a brick: none, usb and bluetooth.

A :class:`LinkModel` gives the one-way delay of a message of ``n_bytes`` (the telegram; framing is accounted inside)
towards the brick and back to the host.  ``emu://?link=...`` advances the brick's virtual clock by these delays
around each request; the served endpoints (``nxt-hil emulate``) hold requests and replies back by them, each endpoint
by the model its wire implies unless ``--link`` says otherwise (pty and tcp ``bluetooth``, nxt-server ``usb``:
``emulator.serve.DEFAULT_LINKS``).  ``none`` is no real link: host code that polls without sleeping (nxt-python's
I²C status loop) outruns the brick on it.

The numbers model the wire and the firmware, not the host: reference §1 (fw) says a USB telegram is read and
answered within the firmware's 1 ms pass, and each change of direction over Bluetooth costs about 30 ms.  Host
loops measured on hardware (USB ~10–20 ms, Bluetooth ~100–150 ms per sensor read; NXT-G ~13 transactions/s over
Bluetooth, i.e. ~77 ms each) are slower than one modelled transaction because they add the host's OS, driver and
Python time and usually make two or more transactions per loop (set + read).  The models are therefore lower bounds
of what a real link costs; see docs/links.md for the derivation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["LinkModel", "LINK_MODELS", "NONE", "USB", "BLUETOOTH", "get_link_model"]

#: USB full speed: the host controller schedules bulk transfers in 1 ms frames.
USB_FRAME_MS = 1.0
#: One 64-byte bulk packet plus token/handshake/bit-stuffing overhead (~80 bytes) at 12 Mbit/s ≈ 0.053 ms.
USB_PACKET_MS = 80 * 8 / 12_000.0
USB_PACKET_BYTES = 64

#: Each change of direction over the Bluetooth link (reference §1).
BT_TURNAROUND_MS = 30.0
#: Assumed throughput bound: the firmware's UART between the ARM and the BlueCore BC4 runs at 460.8 kbaud, 8N1
#: (10 bits a byte).  This is an assumption recalled from the firmware's Bluetooth driver, not a measurement; the
#: radio (Bluetooth 2.0 SPP) is faster than this UART, so the UART bounds the rate.
BT_UART_BAUD = 460_800
BT_BYTE_MS = 10 * 1000.0 / BT_UART_BAUD
BT_PREFIX_BYTES = 2


@dataclass(frozen=True)
class LinkModel:
    """One-way delays in milliseconds, as functions of the telegram length in bytes."""

    name: str
    to_brick: Callable[[int], float]
    to_host: Callable[[int], float]
    doc: str = ""

    def to_brick_ms(self, n_bytes: int) -> float:
        """Delay from the host's write to the firmware seeing the request."""
        return self.to_brick(n_bytes)

    def to_host_ms(self, n_bytes: int) -> float:
        """Delay from the firmware's reply to the host's read returning it."""
        return self.to_host(n_bytes)

    def round_trip_ms(self, request_bytes: int, reply_bytes: int) -> float:
        return self.to_brick_ms(request_bytes) + self.to_host_ms(reply_bytes)


def _usb_packets(n_bytes: int) -> int:
    return max(1, -(-n_bytes // USB_PACKET_BYTES))


def _usb(n_bytes: int) -> float:
    # waiting for the next frame / the firmware's next 1 ms pass, then the packets themselves
    return USB_FRAME_MS + _usb_packets(n_bytes) * USB_PACKET_MS


def _bt(n_bytes: int) -> float:
    return BT_TURNAROUND_MS + (n_bytes + BT_PREFIX_BYTES) * BT_BYTE_MS


NONE = LinkModel("none", lambda n: 0.0, lambda n: 0.0, "no latency: the brick answers in zero time")
USB = LinkModel("usb", _usb, _usb, "1 ms frame/firmware pass + 0.053 ms per 64-byte packet, each way")
BLUETOOTH = LinkModel("bluetooth", _bt, _bt, "30 ms turnaround + 21.7 µs per byte (460.8 kbaud UART), each way")

LINK_MODELS: dict[str, LinkModel] = {m.name: m for m in (NONE, USB, BLUETOOTH)}


def get_link_model(name: str) -> LinkModel:
    try:
        return LINK_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown link model {name!r}; choose one of {', '.join(LINK_MODELS)}") from None
