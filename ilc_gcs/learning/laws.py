"""Generic ILC laws on a sampled grid: P, D, PD in offline, online and online-offline form, and SPD.

All are the PD-PD law of eq. 4.10 with some gains zero::

    u_{k+1}(t) = u_k(t) + s(k) [Kp1 e_{k+1}(t) + Kd1 de_{k+1}(t)] + Kp2 e_k(t+L) + Kd2 de_k(t+L)

online terms (Kp1, Kd1; eq. 4.78) use the current run's error, offline terms (Kp2, Kd2; eq. 4.3)
the stored error of the last run, L = ``lead_samples`` (a lead matching the relative degree,
ERRATA robustness study). SPD multiplies the online gains by the schedule s(k) (eqs. 4.84, 4.85).
The law knows nothing of the plant: channels are just columns.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from .memory import IterationMemory
from .qfilter import QFilter
from .schedules import ConstantSchedule, GainSchedule, make_schedule

LAW_NAMES = ("p_off", "d_off", "pd_off", "p_on", "d_on", "pd_on", "p_onoff", "d_onoff", "pd_onoff", "spd", "spd_pd")


@dataclass(frozen=True)
class PDGains:
    """Per-channel gains of eq. 4.10; arrays of length m (one entry per channel)."""

    kp_on: tuple[float, ...]
    kd_on: tuple[float, ...]
    kp_off: tuple[float, ...]
    kd_off: tuple[float, ...]

    def __post_init__(self) -> None:
        lengths = {len(self.kp_on), len(self.kd_on), len(self.kp_off), len(self.kd_off)}
        if len(lengths) != 1:
            raise ValueError(f"gain vectors must have equal length, got kp_on {len(self.kp_on)}, "
                             f"kd_on {len(self.kd_on)},"
                             f" kp_off {len(self.kp_off)}, kd_off {len(self.kd_off)}")
        for name in ("kp_on", "kd_on", "kp_off", "kd_off"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"gain vector {name} contains NaN or inf")

    @property
    def n_channels(self) -> int:
        return len(self.kp_on)

    def as_dict(self) -> dict[str, list[float]]:
        return {k: list(map(float, getattr(self, k))) for k in ("kp_on", "kd_on", "kp_off", "kd_off")}


def gains_for_law(law: str, kp: NDArray[np.float64] | Sequence[float], kd: NDArray[np.float64] | Sequence[float],
                  kp_off: NDArray[np.float64] | Sequence[float] | None = None,
                  kd_off: NDArray[np.float64] | Sequence[float] | None = None) -> PDGains:
    """Gains for a named law: zero the terms the law does not use (e.g. 'p_on' keeps only kp online)."""
    if law not in LAW_NAMES:
        raise ValueError(f"unknown ILC law {law!r}; known: {', '.join(LAW_NAMES)}")
    kp = np.asarray(kp, dtype=float)
    kd = np.asarray(kd, dtype=float)
    if kp.shape != kd.shape:
        raise ValueError(f"kp has {kp.size} entries but kd has {kd.size}")
    kp_off = kp if kp_off is None else np.asarray(kp_off, dtype=float)
    kd_off = kd if kd_off is None else np.asarray(kd_off, dtype=float)
    z = np.zeros_like(kp)
    use_p = not law.startswith("d_")
    use_d = not law.startswith("p_")
    online = law.endswith("_on") or law.endswith("_onoff") or law.startswith("spd")
    offline = law.endswith("_off") or law.endswith("_onoff") or law == "spd_pd"
    return PDGains(
        kp_on=tuple(kp if (online and use_p) else z), kd_on=tuple(kd if (online and use_d) else z),
        kp_off=tuple(kp_off if (offline and use_p) else z), kd_off=tuple(kd_off if (offline and use_d) else z),
    )


@dataclass(frozen=True)
class LawConfig:
    """Everything that defines a law besides its gains."""

    schedule: GainSchedule = field(default_factory=ConstantSchedule)
    qfilter: QFilter | None = None
    u_min: tuple[float, ...] | None = None
    u_max: tuple[float, ...] | None = None
    lead_samples: int | tuple[int, ...] = 0     # one for all channels, or one per channel
    filter_offline: bool = False                # Q-filter the offline terms before applying them (noisy e_k)


class PDILC:
    """The PD-PD/SPD-PD law of eq. 4.10 over an :class:`IterationMemory`.

    Per run: ``begin_iteration()``, then ``input(i, e, de)`` once per grid sample in order,
    then ``end_iteration()`` which commits the applied inputs as the new stored table (the
    online ILC stores what it applied), Q-filters and saturates it. ``abort_iteration()``
    drops the run and leaves the memory exactly as it was.
    """

    def __init__(self, gains: PDGains, memory: IterationMemory, config: LawConfig | None = None) -> None:
        if gains.n_channels != len(memory.channels):
            raise ValueError(f"gain vectors have {gains.n_channels} entries but the memory has"
                             f" {len(memory.channels)} channels ({', '.join(memory.channels)})")
        self.gains = gains
        self.memory = memory
        self.config = config or LawConfig()
        self._kp_on = np.asarray(gains.kp_on)
        self._kd_on = np.asarray(gains.kd_on)
        self._kp_off = np.asarray(gains.kp_off)
        self._kd_off = np.asarray(gains.kd_off)
        m = len(memory.channels)
        for name in ("u_min", "u_max"):
            bound = getattr(self.config, name)
            if bound is not None and len(bound) != m:
                raise ValueError(f"{name} has {len(bound)} entries, expected {m}")
        lead = self.config.lead_samples
        leads = (lead,) * m if isinstance(lead, int) else tuple(lead)
        if len(leads) != m or any(int(v) != v or v < 0 or v >= memory.n_samples for v in leads):
            raise ValueError(f"lead_samples must be one integer or {m} integers in [0, {memory.n_samples - 1}],"
                             f" got {lead!r}")
        self._leads = np.asarray(leads, dtype=int)
        self._applied: NDArray[np.float64] | None = None
        self._e: NDArray[np.float64] | None = None
        self._de: NDArray[np.float64] | None = None
        self._factor = 1.0
        self._offline_ff: NDArray[np.float64] | None = None

    @property
    def k_next(self) -> int:
        return self.memory.k + 1

    @property
    def factor(self) -> float:
        return self._factor

    def begin_iteration(self) -> float:
        """Start iteration k+1; returns s(k+1)."""
        mem = self.memory
        self._factor = self.config.schedule.factor(self.k_next, mem.last_max_error, mem.schedule_factor)
        n, m = mem.u.shape
        self._applied = np.full((n, m), np.nan)
        self._e = np.zeros((n, m))
        self._de = np.zeros((n, m))
        rows = np.arange(n)[:, None]
        idx = np.minimum(rows + self._leads[None, :], n - 1)      # e_k(t + L), held at the end
        cols = np.arange(m)[None, :]
        e_prev, de_prev = mem.e[idx, cols], mem.de[idx, cols]
        offline = e_prev * self._kp_off + de_prev * self._kd_off
        if self.config.filter_offline and self.config.qfilter is not None:
            offline = self.config.qfilter.apply(offline)
        self._offline_ff = mem.u + offline
        return self._factor

    def set_online_kp(self, kp_on: Sequence[float]) -> None:
        """Replace the online proportional gains (between iterations: a learner that stiffens its feedback)."""
        self.gains = replace(self.gains, kp_on=tuple(float(v) for v in kp_on))
        self._kp_on = np.asarray(self.gains.kp_on)

    def limit_factor(self, s_max: float) -> float:
        """Cap this iteration's s(k) at ``s_max`` (after ``begin_iteration``); returns the factor used."""
        self._factor = min(self._factor, s_max)
        return self._factor

    def feedforward(self, i: int) -> NDArray[np.float64]:
        """u_k(t_i) plus the offline terms: what is applied before this run's feedback."""
        if self._offline_ff is None:
            raise RuntimeError("begin_iteration() must be called first")
        return self._offline_ff[i]

    def input(self, i: int, e: NDArray[np.float64], de: NDArray[np.float64]) -> NDArray[np.float64]:
        """The input to apply at grid sample i given this run's error and error rate there."""
        if self._applied is None or self._offline_ff is None or self._e is None or self._de is None:
            raise RuntimeError("begin_iteration() must be called first")
        u = self.propose(i, e, de)
        self.record(i, e, de, u)
        return u

    def propose(self, i: int, e: NDArray[np.float64], de: NDArray[np.float64]) -> NDArray[np.float64]:
        """The law's input at sample i, not yet recorded (a caller may clamp it, then ``record()``)."""
        return self.feedforward(i) + self._factor * (self._kp_on * e + self._kd_on * de)

    def record(self, i: int, e: NDArray[np.float64], de: NDArray[np.float64], applied: NDArray[np.float64]) -> None:
        """Store what was applied at sample i (when a caller post-processes the input, e.g. clamps it)."""
        assert self._applied is not None and self._e is not None and self._de is not None
        self._applied[i] = applied
        self._e[i] = e
        self._de[i] = de

    def end_iteration(self, max_error: float | None = None) -> IterationMemory:
        """Commit the run: stored table := applied inputs, Q-filtered and saturated."""
        if self._applied is None or self._e is None or self._de is None:
            raise RuntimeError("begin_iteration() must be called first")
        applied = self._applied
        missing = np.isnan(applied).any(axis=1)
        if missing.any():
            first = int(np.argmax(missing))
            raise RuntimeError(f"iteration incomplete: no input recorded at sample {first}; abort it instead")
        table = applied
        if self.config.qfilter is not None:
            table = self.config.qfilter.apply(table)
        if self.config.u_min is not None:
            table = np.maximum(table, np.asarray(self.config.u_min))
        if self.config.u_max is not None:
            table = np.minimum(table, np.asarray(self.config.u_max))
        mem = self.memory
        mem.u = np.array(table, dtype=float)
        mem.e = self._e
        mem.de = self._de
        mem.k += 1
        mem.schedule_factor = self._factor
        mem.last_max_error = max_error
        if max_error is not None:
            mem.history.append(float(max_error))
        self._applied = self._e = self._de = self._offline_ff = None
        return mem

    def abort_iteration(self) -> None:
        """Forget the current run; the memory is untouched."""
        self._applied = self._e = self._de = self._offline_ff = None


def make_law(law: str, kp: list[float] | NDArray[np.float64], kd: list[float] | NDArray[np.float64],
             memory: IterationMemory, config: LawConfig | None = None,
             schedule: str | GainSchedule | None = None) -> PDILC:
    """Build a named law ('pd_on', 'spd', ...) over a memory.

    SPD uses ``schedule`` by name if given, else the schedule in ``config``, else s(k) = k.
    """
    gains = gains_for_law(law, kp, kd)
    config = config or LawConfig()
    if law.startswith("spd") and (schedule is not None or isinstance(config.schedule, ConstantSchedule)):
        sched = schedule if (schedule is not None and not isinstance(schedule, str)) else make_schedule(schedule or "k")
        config = replace(config, schedule=sched)
    return PDILC(gains, memory, config)
