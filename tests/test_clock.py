"""The real-time clock's catch-up rule: at most max_lag_s of simulation is stepped at once, the rest slips."""
from __future__ import annotations

import pytest

from sitl_plant.clock import RealtimeClock


def test_a_plant_far_behind_steps_at_most_max_lag_then_the_target_slips() -> None:
    clock = RealtimeClock(speed=1e6, max_lag_s=0.5)       # a microsecond of wall time is a second of simulation
    period_us = 10_000
    assert clock.due_periods(0, period_us) == 50            # 0.5 s of 10 ms periods, however far behind
    # re-anchored at the end of those 50 periods: what is due now is what wall time added since
    assert clock.due_periods(50 * period_us, period_us) <= 50
    assert clock.target_us() >= 50 * period_us


def test_a_plant_ahead_of_its_clock_steps_nothing_and_bad_settings_are_refused() -> None:
    clock = RealtimeClock(speed=1.0)
    assert clock.due_periods(10_000_000, 10_000) == 0       # 10 s ahead of a clock that just started
    assert clock.wall_until(10_000_000) > 9.0
    with pytest.raises(ValueError):
        RealtimeClock(speed=0.0)
    with pytest.raises(ValueError):
        RealtimeClock(speed=1.0, max_lag_s=0.0)
