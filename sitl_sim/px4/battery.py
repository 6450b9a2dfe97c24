"""A 3S LiPo as the simulator reports it: current from the rotor thrust, charge used, voltage."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["Battery"]

LOW_REMAINING = 0.15  # below this fraction the battery is "low": failsafe and unhealthy sensor bits


class Battery:
    """Coulomb counting with a current proportional to the total rotor thrust (plus avionics)."""

    def __init__(self, capacity_mah: float) -> None:
        self.capacity_mah = capacity_mah
        self.consumed_mah = 0.0
        self.current_a = 0.0

    def step(self, dt_s: float, rotor_thrust_n: Sequence[float]) -> None:
        self.current_a = 0.3 + 1.2 * sum(rotor_thrust_n)
        self.consumed_mah += self.current_a * dt_s / 3.6

    @property
    def remaining(self) -> float:
        """Fraction of the capacity left, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def ok(self) -> bool:
        return self.remaining > LOW_REMAINING

    @property
    def voltage_v(self) -> float:
        """Pack voltage: 3 cells from 3.5 V (empty) to 4.2 V (full), minus the load drop."""
        return 3.0 * (3.5 + 0.7 * self.remaining) - 0.01 * self.current_a
