"""Switching-gain schedules s(k) for SPD ILC (eq. 4.84; ERRATA item 13; sec. 6.3)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class GainSchedule(Protocol):
    """s(k): the factor on the online gains at iteration k (k >= 1)."""

    @property
    def name(self) -> str: ...

    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float: ...


@dataclass(frozen=True)
class ConstantSchedule:
    """s(k) = 1: plain PD online ILC (eq. 4.78)."""

    name: str = "const"

    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float:
        _check_k(k)
        return 1.0


@dataclass(frozen=True)
class LinearSchedule:
    """s(k) = k, as eq. 4.84 writes it."""

    name: str = "k"

    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float:
        _check_k(k)
        return float(k)


@dataclass(frozen=True)
class FactorialSchedule:
    """s(k) = k!, what the listing computes by multiplying the gains by k every iteration."""

    name: str = "k!"

    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float:
        _check_k(k)
        return float(math.factorial(k))


@dataclass(frozen=True)
class BoundedSchedule:
    """s(k) = min(k, s_max), frozen once the last iteration's max error is below ``error_threshold``.

    Sec. 6.3 proposes to stop switching once the error is small; the cap keeps sampled
    loops inside their stability limit (ERRATA, sampled split study). The schedule is a
    pure function of (k, last error, previous factor), so a resumed learner continues it
    from the stored schedule state.
    """

    s_max: float = 3.0
    error_threshold: float = 1e-2
    name: str = "bounded"

    def factor(self, k: int, last_max_error: float | None, previous: float | None) -> float:
        _check_k(k)
        if previous is not None and last_max_error is not None and last_max_error < self.error_threshold:
            return previous
        return float(min(k, self.s_max))


def make_schedule(name: str, s_max: float = 3.0, error_threshold: float = 1e-2) -> GainSchedule:
    """Schedule by name: 'const', 'k', 'k!' or 'bounded'."""
    if name == "const":
        return ConstantSchedule()
    if name == "k":
        return LinearSchedule()
    if name in ("k!", "factorial"):
        return FactorialSchedule()
    if name == "bounded":
        return BoundedSchedule(s_max=s_max, error_threshold=error_threshold)
    raise ValueError(f"unknown gain schedule {name!r}; known: const, k, k!, bounded")


def _check_k(k: int) -> None:
    if k < 1:
        raise ValueError(f"iteration index k must be >= 1, got {k}")
