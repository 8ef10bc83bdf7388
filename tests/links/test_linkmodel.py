"""The latency models' numbers (docs/links.md states them)."""

from __future__ import annotations

import pytest

from emulator.linkmodel import LINK_MODELS, get_link_model


def test_models():
    assert set(LINK_MODELS) == {"none", "usb", "bluetooth"}
    none, usb, bt = (LINK_MODELS[n] for n in ("none", "usb", "bluetooth"))
    assert none.round_trip_ms(64, 64) == 0
    assert usb.to_brick_ms(2) == pytest.approx(1.0533, abs=1e-3)
    assert usb.to_host_ms(65) == pytest.approx(1.1067, abs=1e-3)  # two packets
    assert bt.to_brick_ms(2) == pytest.approx(30 + 4 * 10 / 460.8, abs=1e-6)
    assert bt.round_trip_ms(3, 16) >= 60
    assert bt.to_host_ms(124) == pytest.approx(32.73, abs=0.01)  # a 118-byte Read reply


def test_unknown_model():
    with pytest.raises(ValueError, match="none, usb, bluetooth"):
        get_link_model("wifi")
