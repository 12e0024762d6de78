"""The vehicle's battery: a 4S LiPo drained by the commanded thrust (SYS_STATUS, BATTERY_STATUS)."""
from __future__ import annotations

from dataclasses import dataclass

from sitl_plant.params_table import ParamTable

CAPACITY_PARAM = "BATT_CAPACITY"       # mAh


@dataclass(frozen=True)
class BatteryModel:
    """Cell voltages (full, empty), cells, and the current drawn: idle + per newton of thrust when
    armed, a trickle when disarmed."""

    full_cell_v: float = 4.2
    empty_cell_v: float = 3.5
    cells: int = 4
    idle_current_a: float = 0.5
    current_per_thrust_a_n: float = 1.5
    disarmed_current_a: float = 0.1


class Battery:
    """Charge used so far and what it reads as; capacity from the BATT_CAPACITY parameter."""

    def __init__(self, params: ParamTable, model: BatteryModel = BatteryModel()) -> None:
        self.params = params
        self.model = model
        self.consumed_mah = 0.0

    def current_a(self, armed: bool, thrust_n: float) -> float:
        """The current drawn at this thrust command."""
        m = self.model
        return m.idle_current_a + m.current_per_thrust_a_n * thrust_n if armed else m.disarmed_current_a

    def drain(self, dt_s: float, armed: bool, thrust_n: float) -> None:
        """dt_s of discharge at this thrust command."""
        self.consumed_mah += self.current_a(armed, thrust_n) * dt_s / 3.6

    def remaining_pct(self) -> int:
        """Charge left, 0..100 %."""
        cap = self.params.get(CAPACITY_PARAM)
        return int(max(0.0, min(100.0, 100.0 * (1.0 - self.consumed_mah / cap))))

    def voltage_v(self) -> float:
        """Pack voltage, linear in the charge left between the empty and the full cell voltage."""
        m = self.model
        frac = self.remaining_pct() / 100.0
        return m.cells * (m.empty_cell_v + (m.full_cell_v - m.empty_cell_v) * frac)
