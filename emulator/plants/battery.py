"""The brick's battery pack: six AA cells behind an internal resistance, read by the AVR co-processor.

The terminal voltage sags under load, V = Voc − I·R, and that sagging voltage is what the H-bridges switch, so
a motor's top speed depends on how hard the others are working (models.md §1).
"""

from __future__ import annotations

from dataclasses import dataclass

#: The AVR reports the battery as a 10-bit ADC value; the firmware turns it into millivolts with this factor
#: (NXT firmware ``c_ui``/``d_ioctrl``: ``BatteryVoltage = (IoFromAvr.Battery & 0x3FF) * 13.848``).
AVR_MV_PER_COUNT = 13.848


@dataclass
class BatteryParams:
    """Parameters of the battery pack.

    Attributes:
        open_circuit_mv: open-circuit voltage. Default 9000 mV: six fresh alkaline AA cells at 1.5 V each.
            Rechargeable NXT packs (7.4 V Li-ion) or tired cells (~8000 mV) are set here.
        internal_resistance_ohm: series resistance of the pack, holders and wiring. Default 0.75 Ω: a fresh
            alkaline AA cell has ~0.1–0.15 Ω, six in series ~0.6–0.9 Ω (manufacturers' data sheets, e.g.
            Energizer E91), so a stalled pair of motors (~2 A) drops the terminal voltage by ~1.5 V.
        discharge_mv_per_as: drop of the open-circuit voltage per ampere-second drawn (slow discharge).
            Default 0.0 (off); ~0.3 mV/A·s makes a 2500 mAh pack lose ~2.7 V over its capacity.
        min_open_circuit_mv: floor of the open-circuit voltage under discharge (flat pack).
    """

    open_circuit_mv: float = 9000.0
    internal_resistance_ohm: float = 0.75
    discharge_mv_per_as: float = 0.0
    min_open_circuit_mv: float = 5400.0


class Battery:
    """Battery pack state: open-circuit voltage and the current drawn in the last step."""

    __slots__ = ("params", "open_circuit_mv", "current_a", "_r_mohm")

    def __init__(self, params: BatteryParams | None = None) -> None:
        self.params = params if params is not None else BatteryParams()
        self.open_circuit_mv: float = float(self.params.open_circuit_mv)
        self.current_a: float = 0.0
        # millivolts per ampere, kept as a float so voltage_mv is one multiply-add
        self._r_mohm = self.params.internal_resistance_ohm * 1000.0

    @property
    def voltage_mv(self) -> float:
        """Terminal voltage in mV with the current of the last step flowing (V = Voc − I·R, never below 0)."""
        v = self.open_circuit_mv - self.current_a * self._r_mohm
        return v if v > 0.0 else 0.0

    def step(self, dt_s: float, current_a: float) -> None:
        """Draw ``current_a`` (A, positive = discharge) for ``dt_s`` seconds."""
        self.current_a = current_a
        k = self.params.discharge_mv_per_as
        if k and current_a > 0.0:
            v = self.open_circuit_mv - k * current_a * dt_s
            floor = self.params.min_open_circuit_mv
            self.open_circuit_mv = v if v > floor else floor

    def avr_reading(self) -> int:
        """The 10-bit value the AVR reports for the terminal voltage (truncated, clamped to 0..1023)."""
        value = int(self.voltage_mv / AVR_MV_PER_COUNT)
        return 0 if value < 0 else (1023 if value > 1023 else value)

    def reported_mv(self) -> int:
        """Millivolts as the firmware reports them: ``int((avr & 0x3FF) * 13.848)``."""
        return int((self.avr_reading() & 0x3FF) * AVR_MV_PER_COUNT)
