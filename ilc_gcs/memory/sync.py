"""IterationMemory <-> IterationRecord: what the ground station keeps of a learned iteration, in one place.

A record of the position loop holds, on the memory's grid ``t_s``:

* ``inputs``: the stored inputs u_k of the learner's channels (u1 ux uy dux duy, eq. 4.79), in the
  units the learner uses (``CHANNEL_UNITS``: u1 is specific thrust in m/s^2, hover = g, the thesis's
  (b/m) u1; not the thesis's Omega^2 sums);
* ``errors``: ``e_<channel>`` and ``de_<channel>``, the error and error rate the law stored for each
  channel (e_u1 is Z_d - Z in m, de_dux is the x acceleration error in m/s^2, ...);
* ``schedule``: the schedule's name and parameters plus its state: ``factor`` s(k), ``last_max_error_m``
  and ``history_m`` (IterationMemory.schedule_factor, last_max_error, history).

``memory_from_record`` restores the memory exactly (resume: same bits, the law continues at k+1);
``warm_memory_from_record`` copies only u (warm start: k = 0, e = de = 0, schedule fresh).
"""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.records import IterationRecord
from protocol.summary import IterationSummary

from ..learning.memory import IterationMemory

# channel -> (unit of u, unit of e, unit of de); quad_learner's channel table
CHANNEL_UNITS: dict[str, tuple[str, str, str]] = {
    "u1": ("m/s^2", "m", "m/s"),
    "ux": ("1", "m", "m/s"),
    "uy": ("1", "m", "m/s"),
    "dux": ("1/s", "m/s", "m/s^2"),
    "duy": ("1/s", "m/s", "m/s^2"),
}


class MemoryMismatchError(ValueError):
    """A valid record that cannot be used here: other channels, units, grid or loop."""


class MemoryLimitError(MemoryMismatchError):
    """Learned inputs the vehicle cannot fly: thrust outside [0, 1] of its maximum or tilt beyond the bound."""


@dataclass(frozen=True)
class InputLimits:
    """What a learned input may ask of the vehicle: its maximum specific thrust (g / hover thrust) and the
    configured tilt bound (``[safety] max_tilt_deg``)."""

    max_specific_thrust_m_s2: float
    max_tilt_deg: float


def check_input_limits(memory: IterationMemory, limits: InputLimits) -> None:
    """Refuse (``MemoryLimitError``) a memory whose stored u1 is outside [0, 1] of the maximum thrust or whose
    (u_x, u_y) tilt the thrust beyond the bound. Eqs. 4.81-4.82 give u_x^2 + u_y^2 = sin^2 of the total tilt
    (heading-independent, and never less than |roll| or |pitch|), so the tilt is asin(|(u_x, u_y)|)."""
    cols = {ch: memory.u[:, c] for c, ch in enumerate(memory.channels)}
    where = f"the memory after iteration {memory.k}"
    if "u1" in cols:
        thrust = cols["u1"] / limits.max_specific_thrust_m_s2
        bad = np.flatnonzero((thrust < 0.0) | (thrust > 1.0))
        if bad.size:
            i = int(bad[np.argmax(np.abs(thrust[bad] - 0.5))])
            raise MemoryLimitError(f"{where} asks for thrust {thrust[i]:.3f} of the maximum "
                                   f"at t = {memory.t_s[i]:.2f} s "
                                   f"(u1 = {cols['u1'][i]:.3f} m/s^2, maximum {limits.max_specific_thrust_m_s2:.3f}); "
                                   f"allowed [0, 1] ({bad.size} sample(s) outside)")
    if "ux" in cols and "uy" in cols:
        tilt_deg = np.degrees(np.arcsin(np.minimum(np.hypot(cols["ux"], cols["uy"]), 1.0)))
        i = int(np.argmax(tilt_deg))
        if tilt_deg[i] > limits.max_tilt_deg:
            n = int(np.count_nonzero(tilt_deg > limits.max_tilt_deg))
            raise MemoryLimitError(f"{where} asks for a tilt of {tilt_deg[i]:.1f} deg at t = {memory.t_s[i]:.2f} s "
                                   f"(u_x {cols['ux'][i]:.3f}, u_y {cols['uy'][i]:.3f}); the bound is "
                                   f"{limits.max_tilt_deg:g} deg ({n} sample(s) beyond)")


def error_name(channel: str) -> str:
    """Record name of a channel's stored error e_k."""
    return f"e_{channel}"


def rate_name(channel: str) -> str:
    """Record name of a channel's stored error rate de_k."""
    return f"de_{channel}"


def _units(channel: str) -> tuple[str, str, str]:
    if channel not in CHANNEL_UNITS:
        raise MemoryMismatchError(f"no unit known for learner channel {channel!r}")
    return CHANNEL_UNITS[channel]


@dataclass(frozen=True)
class RecordContext:
    """The part of a record that is fixed for a whole run: who, what mission, which law and gains."""

    vehicle_id: str
    mission: str
    law: str
    gains: dict[str, list[float]]
    schedule_params: dict[str, Any]          # name and parameters of s(k), no state
    mission_params: dict[str, Any]
    vehicle_params: dict[str, Any]

    def record(self, memory: IterationMemory, summary: IterationSummary,
               created_unix_s: float | None = None) -> IterationRecord:
        """The record of ``memory`` right after iteration ``memory.k`` (whose summary is given)."""
        inputs, errors, units = {}, {}, {"t_s": "s"}
        for c, ch in enumerate(memory.channels):
            u_unit, e_unit, de_unit = _units(ch)
            inputs[ch] = memory.u[:, c]
            errors[error_name(ch)] = memory.e[:, c]
            errors[rate_name(ch)] = memory.de[:, c]
            units.update({ch: u_unit, error_name(ch): e_unit, rate_name(ch): de_unit})
        schedule = {**self.schedule_params, "factor": memory.schedule_factor,
                    "last_max_error_m": memory.last_max_error, "history_m": [float(v) for v in memory.history]}
        return IterationRecord(
            vehicle_id=self.vehicle_id, mission=self.mission, k=memory.k, law=self.law, gains=self.gains,
            schedule=schedule, t_s=memory.t_s, inputs=inputs, errors=errors, summary=summary,
            mission_params=self.mission_params, vehicle_params=self.vehicle_params,
            created_unix_s=time.time() if created_unix_s is None else created_unix_s, loop="position", units=units)


def _check_channels(record: IterationRecord, channels: tuple[str, ...], need_errors: bool) -> None:
    where = f"{record.vehicle_id}/{record.mission} k={record.k}"
    if record.loop != "position":
        raise MemoryMismatchError(f"{where} is a {record.loop}-loop record, not a position-loop one")
    if tuple(record.inputs) != tuple(channels):
        raise MemoryMismatchError(f"{where} has inputs {tuple(record.inputs)}, this learner needs {tuple(channels)}")
    for ch in channels:
        u_unit, e_unit, de_unit = _units(ch)
        pairs = [(ch, u_unit)] + ([(error_name(ch), e_unit), (rate_name(ch), de_unit)] if need_errors else [])
        for name, unit in pairs:
            if name not in record.units:
                raise MemoryMismatchError(f"{where} lacks the stored error {name!r}")
            if record.units[name] != unit:
                raise MemoryMismatchError(f"{where}: {name} is in {record.units[name]}, this learner uses {unit}")


def _check_grid(record: IterationRecord, t_s: NDArray[np.float64] | None) -> None:
    if t_s is None:
        return
    if len(t_s) != record.n_samples or not np.allclose(t_s, record.t_s, rtol=0.0, atol=1e-9):
        raise MemoryMismatchError(
            f"{record.vehicle_id}/{record.mission} k={record.k} is on a grid of {record.n_samples} samples "
            f"({record.t_s[0]:g}..{record.t_s[-1]:g} s); this mission's grid has {len(t_s)} "
            f"({t_s[0]:g}..{t_s[-1]:g} s)")


def _optional_float(schedule: dict[str, Any], name: str, where: str) -> float | None:
    if name not in schedule:
        raise MemoryMismatchError(f"{where}: schedule state lacks {name!r}")
    v = schedule[name]
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MemoryMismatchError(f"{where}: schedule {name} must be a finite number or null, got {v!r}")
    return float(v)


def trajectory_digest(trajectory: Any, t_s: NDArray[np.float64]) -> str:
    """SHA-256 of the desired position, velocity and acceleration on the grid (rounded to 1e-9):
    two missions with the same grid but another path get different digests."""
    s = trajectory.sample(np.asarray(t_s, dtype=float))
    data = np.round(np.hstack([s.pos_m, s.vel_m_s, s.acc_m_s2, s.yaw_rad[:, None]]), 9) + 0.0   # no -0.0
    return hashlib.sha256(np.ascontiguousarray(data, dtype="<f8").tobytes()).hexdigest()


def check_same_trajectory(record: IterationRecord, digest: str) -> None:
    """Resume only on the path the memory was learned on (``MemoryMismatchError`` otherwise)."""
    mp = record.mission_params
    stored = mp["trajectory_sha256"] if "trajectory_sha256" in mp else None
    if stored is not None and stored != digest:
        raise MemoryMismatchError(
            f"{record.vehicle_id}/{record.mission} k={record.k} was learned on another trajectory "
            f"(sha256 {str(stored)[:12]}..., this mission {digest[:12]}...): resume it with the same mission, "
            f"or warm-start from it")


def memory_from_record(record: IterationRecord, channels: tuple[str, ...],
                       t_s: NDArray[np.float64] | None = None) -> IterationMemory:
    """The exact memory after iteration ``record.k`` (resume); ``MemoryMismatchError`` if it does not fit."""
    _check_channels(record, channels, need_errors=True)
    _check_grid(record, t_s)
    where = f"{record.vehicle_id}/{record.mission} k={record.k}"
    history = record.schedule["history_m"] if "history_m" in record.schedule else None
    if not isinstance(history, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                for v in history):
        raise MemoryMismatchError(f"{where}: schedule history_m must be a list of numbers, got {history!r}")
    return IterationMemory(
        t_s=record.t_s.copy(), channels=tuple(channels),
        u=np.column_stack([record.inputs[ch] for ch in channels]),
        e=np.column_stack([record.errors[error_name(ch)] for ch in channels]),
        de=np.column_stack([record.errors[rate_name(ch)] for ch in channels]),
        k=record.k, schedule_factor=_optional_float(record.schedule, "factor", where),
        last_max_error=_optional_float(record.schedule, "last_max_error_m", where),
        history=[float(v) for v in history])


def warm_memory_from_record(record: IterationRecord, channels: tuple[str, ...],
                            t_s: NDArray[np.float64]) -> IterationMemory:
    """A fresh memory on ``t_s`` whose stored inputs are the record's (warm start): k = 0, e = de = 0."""
    _check_channels(record, channels, need_errors=False)
    _check_grid(record, t_s)
    memory = IterationMemory.zeros(np.asarray(t_s, dtype=float), tuple(channels))
    memory.u = np.column_stack([record.inputs[ch] for ch in channels])
    return memory
