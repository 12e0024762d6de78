"""Switching-gain schedules s(k) (eq. 4.84, ERRATA item 13, sec. 6.3)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_gcs.learning.laws import make_law
from ilc_gcs.learning.memory import IterationMemory
from ilc_gcs.learning.schedules import (
    BoundedSchedule,
    ConstantSchedule,
    FactorialSchedule,
    LinearSchedule,
    make_schedule,
)


def test_linear_schedule_is_k() -> None:
    s = make_schedule("k")
    assert [s.factor(k, None, None) for k in range(1, 7)] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_factorial_schedule_is_k_factorial() -> None:
    s = make_schedule("k!")
    assert [s.factor(k, None, None) for k in range(1, 7)] == [1.0, 2.0, 6.0, 24.0, 120.0, 720.0]
    assert make_schedule("factorial").factor(9, None, None) == math.factorial(9)


def test_factorial_is_the_listings_repeated_multiplication_by_k() -> None:
    """The listing multiplies the gains by k every iteration (ERRATA 13): K(k) = k K(k-1)."""
    gain, s = 1.0, FactorialSchedule()
    for k in range(1, 10):
        gain *= k
        assert s.factor(k, None, None) == gain


def test_constant_schedule_ignores_history() -> None:
    s = ConstantSchedule()
    assert {s.factor(k, err, prev) for k, err, prev in [(1, None, None), (5, 1e-9, 4.0), (50, 3.0, 2.0)]} == {1.0}


def test_bounded_schedule_caps_at_s_max() -> None:
    s = BoundedSchedule(s_max=3.0, error_threshold=1e-2)
    large_error = 1.0
    factors = [s.factor(k, large_error if k > 1 else None, None if k == 1 else min(k - 1, 3.0)) for k in range(1, 9)]
    assert factors == [1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0]
    assert BoundedSchedule(s_max=4.5).factor(10, 1.0, 4.0) == 4.5


def test_bounded_schedule_freezes_once_error_is_below_threshold() -> None:
    s = BoundedSchedule(s_max=10.0, error_threshold=1e-2)
    assert s.factor(5, 5e-3, 4.0) == 4.0   # error small: keep the previous factor
    assert s.factor(5, 2e-2, 4.0) == 5.0   # error not small: keep switching
    assert s.factor(5, 1e-2, 4.0) == 5.0   # the threshold itself does not freeze
    assert s.factor(5, 5e-3, None) == 5.0  # nothing to freeze at yet


def test_bounded_schedule_freezes_inside_a_learning_run() -> None:
    """Through PDILC: the factor follows k until the committed max error drops below the threshold."""
    t = np.linspace(0, 1, 5)
    mem = IterationMemory.zeros(t, ("x",))
    law = make_law("spd", [1.0], [0.0], mem, schedule="bounded")
    errors = [1.0, 0.5, 0.2, 0.005, 0.004, 0.5, 0.3]  # the max error reported at the end of each run
    factors = []
    for err in errors:
        factors.append(law.begin_iteration())
        for i in range(5):
            law.input(i, np.zeros(1), np.zeros(1))
        law.end_iteration(err)
    # s_max = 3 by default; frozen at 3 after the 0.005 run; resumes min(k, 3) when the error grows again
    assert factors == [1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 3.0]
    law2 = make_law("spd", [1.0], [0.0], IterationMemory.zeros(t, ("x",)), schedule="bounded")
    f2 = []
    for err in [1.0, 0.005, 0.005, 0.5]:
        f2.append(law2.begin_iteration())
        for i in range(5):
            law2.input(i, np.zeros(1), np.zeros(1))
        law2.end_iteration(err)
    assert f2 == [1.0, 2.0, 2.0, 2.0] and law2.begin_iteration() == 3.0


def test_make_schedule_bounded_passes_parameters() -> None:
    s = make_schedule("bounded", s_max=7.0, error_threshold=0.5)
    assert isinstance(s, BoundedSchedule) and (s.s_max, s.error_threshold) == (7.0, 0.5)
    assert isinstance(make_schedule("const"), ConstantSchedule) and isinstance(make_schedule("k"), LinearSchedule)


def test_unknown_schedule_and_bad_k_raise() -> None:
    with pytest.raises(ValueError, match=r"unknown gain schedule 'k\^2'; known: const, k, k!, bounded"):
        make_schedule("k^2")
    for s in (ConstantSchedule(), LinearSchedule(), FactorialSchedule(), BoundedSchedule()):
        with pytest.raises(ValueError, match="k must be >= 1, got 0"):
            s.factor(0, None, None)
