"""Physical signal models of sensors (what the sensor's ADC would see) — not the firmware's input module."""

from __future__ import annotations

from collections.abc import Callable

from emulator.plants.motor import MotorPort


def _zero() -> float:
    return 0.0


class HiTechnicGyro:
    """HiTechnic NXT gyro (NGY1044): one axis, analog output read by the brick's 10-bit ADC.

    ``raw = offset + drift + rate`` at ~1 count per °/s (HiTechnic data sheet: "approximately 1 count per
    degree per second", range ±360 °/s), rounded to a count, clamped to 0..1023 (models.md §2).

    Args:
        offset_counts: reading at rest. ~600, differing per unit (HiTechnic: typical 580–620).
        drift_counts_per_s: linear drift of the offset (warm-up, battery), counts/s. Default 0.
        noise_std_counts: std of white noise per reading, counts. Default 0 (needs ``rng`` if > 0).
        rng: ``numpy.random.Generator`` for the noise and the random-walk drift.
        rate_source: returns the true angular rate in °/s about the sensor's axis.
        drift_walk_counts_per_sqrt_s: random-walk drift of the offset (counts/√s). Default 0.
        counts_per_deg_per_s: sensitivity (1.0).
    """

    __slots__ = ("offset_counts", "drift_counts_per_s", "noise_std_counts", "rng", "rate_source",
                 "drift_walk_counts_per_sqrt_s", "counts_per_deg_per_s", "t_s", "_walk")

    RANGE_DEG_PER_S = 360.0

    def __init__(
        self,
        offset_counts: float = 600.0,
        drift_counts_per_s: float = 0.0,
        noise_std_counts: float = 0.0,
        rng=None,
        rate_source: Callable[[], float] | None = None,
        drift_walk_counts_per_sqrt_s: float = 0.0,
        counts_per_deg_per_s: float = 1.0,
    ) -> None:
        if (noise_std_counts > 0 or drift_walk_counts_per_sqrt_s > 0) and rng is None:
            raise ValueError("HiTechnicGyro with noise or random-walk drift needs a numpy.random.Generator")
        self.offset_counts = float(offset_counts)
        self.drift_counts_per_s = float(drift_counts_per_s)
        self.noise_std_counts = float(noise_std_counts)
        self.rng = rng
        self.rate_source = rate_source if rate_source is not None else _zero
        self.drift_walk_counts_per_sqrt_s = float(drift_walk_counts_per_sqrt_s)
        self.counts_per_deg_per_s = float(counts_per_deg_per_s)
        self.t_s = 0.0
        self._walk = 0.0

    def step(self, dt_s: float, vbat_mv: float = 0.0) -> None:
        """Advance the drift by ``dt_s`` (so the gyro can sit in a World's plant list)."""
        self.t_s += dt_s
        if self.drift_walk_counts_per_sqrt_s > 0.0:
            self._walk += self.drift_walk_counts_per_sqrt_s * dt_s**0.5 * float(self.rng.standard_normal())

    def motor_ports(self) -> dict[int, MotorPort]:
        return {}

    @property
    def draws_per_step(self) -> int:
        """Random numbers a :meth:`step` draws (the random-walk drift)."""
        return 1 if self.drift_walk_counts_per_sqrt_s > 0.0 else 0

    @property
    def draws_per_reading(self) -> int:
        """Random numbers a :meth:`raw_adc` draws (the white noise)."""
        return 1 if self.noise_std_counts > 0.0 else 0

    def skip_readings(self, n: int, dt_s: float | None, first_dt_s: float | None) -> None:
        """``n`` × (:meth:`step`, then :meth:`raw_adc`) whose readings nobody sees (the brick's steady passes):
        the drift clock, the random walk and the rng stream end where those calls leave them, bit for bit, without
        computing a reading (numpy's ``standard_normal(size=k)`` yields the same numbers as ``k`` single draws).
        The step before the first reading is ``first_dt_s``, the others ``dt_s``; None: no step (the gyro is a
        world plant, or the first reading has no earlier one)."""
        if n <= 0:
            return
        walk = self.drift_walk_counts_per_sqrt_s
        if walk <= 0.0 and dt_s is not None:  # the common case: the clock advances, the noise is drawn
            t = self.t_s
            if first_dt_s is not None:
                t += first_dt_s
            for _ in range(n - 1):
                t += dt_s
            self.t_s = t
            if self.noise_std_counts > 0.0:
                self.rng.standard_normal(n)
            return
        noise = self.noise_std_counts > 0.0
        steps = [first_dt_s] + [dt_s] * (n - 1)
        per = (1 if noise else 0)
        walks = walk > 0.0
        drawn = sum(1 for s in steps if s is not None) * walks + n * per
        z = self.rng.standard_normal(drawn).tolist() if drawn else ()
        j = 0
        t = self.t_s
        for s in steps:
            if s is not None:
                t += s
                if walks:
                    self._walk += walk * s**0.5 * z[j]
                    j += 1
            j += per
        self.t_s = t

    @property
    def bias_counts(self) -> float:
        """Current true zero-rate output (offset + drift), unquantised."""
        return self.offset_counts + self.drift_counts_per_s * self.t_s + self._walk

    def raw_adc(self) -> int:
        """One ADC reading (0..1023)."""
        rate = float(self.rate_source())
        lim = self.RANGE_DEG_PER_S
        rate = lim if rate > lim else (-lim if rate < -lim else rate)
        # bias_counts written out (a reading per 1 ms pass): the same float operations in the same order
        value = self.offset_counts + self.drift_counts_per_s * self.t_s + self._walk + rate * self.counts_per_deg_per_s
        if self.noise_std_counts > 0.0:
            value += self.noise_std_counts * float(self.rng.standard_normal())
        raw = int(round(value))
        return 0 if raw < 0 else (1023 if raw > 1023 else raw)
