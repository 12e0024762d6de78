"""What the ground station observes beside the state it flies on, per iteration, for its report:

* the true tracking error, where the vehicle is a simulator that publishes its ground truth
  (DEBUG_VECT ``TRUTH_NED``, protocol.mavlink_profile.GROUND_TRUTH_NAME; sim only): the max over the
  samples whose ground truth arrived (at the control rate; a lost datagram leaves a gap), none
  below 90 % of them; sample 0 (the reset pose) is left out, its stamp being that of the last state
  before the reset too;
* the fraction of the iteration in which a rotor was saturated, from SERVO_OUTPUT_RAW (PWM at or
  beyond ``pwm_max_us - margin`` or ``pwm_min_us + margin`` on any of the first ``rotors`` outputs
  while armed) or, where sent, ACTUATOR_OUTPUT_STATUS in [0, 1] (sitl_plant: Omega / Omega_max).

Both listen on :attr:`ilc_gcs.link.VehicleLink.listeners` and are indexed by the vehicle's own
stamps, so they match sample n of an iteration (stamp t0 + n T) exactly in lockstep. They read once
per iteration, so their messages are decoded then, not at every step (VehicleLink.read_later, signed
or not; the annotation flushes them first).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from protocol.frames import ned_to_thesis_position
from protocol.mavlink_profile import GROUND_TRUTH_NAME
from protocol.summary import IterationSummary

from ..link import LinkError, VehicleLink
from ..link.connection import mavlink

MIN_TRUTH_FRACTION = 0.9  # below this share of samples with ground truth, no true error is claimed
KEEP_MS = 600_000          # stamps older than this before the newest are dropped (10 min of flight)


def _text(value: Any) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("utf-8", "replace")
    return str(value).rstrip("\x00")


class GroundTruthRecorder:
    """Keeps TRUTH_NED by stamp (ms); the true position at sample n of an iteration."""

    def __init__(self) -> None:
        self._pos: dict[int, NDArray[np.float64]] = {}
        self.received = 0

    def feed(self, msg: Any) -> None:
        if msg.get_type() != "DEBUG_VECT" or _text(msg.name) != GROUND_TRUTH_NAME:
            return
        stamp = int(msg.time_usec) // 1000
        self._pos[stamp] = np.array([float(msg.x), float(msg.y), float(msg.z)])
        self.received += 1
        if len(self._pos) > 2 * KEEP_MS // 10:
            newest = max(self._pos)
            self._pos = {t: p for t, p in self._pos.items() if t > newest - KEEP_MS}

    def true_positions(self, t0_ms: int, dt_ms: float, n: int, period_ms: float) -> NDArray[np.float64] | None:
        """(n, 3) thesis-frame true positions at the samples t0 + i dt that have ground truth (NaN at the
        others), or None if fewer than MIN_TRUTH_FRACTION of those expected at one per ``period_ms`` came.
        Sample 0's stamp is also that of the last state before the reset, so it is left out."""
        out = np.full((n, 3), np.nan)
        end_ms = t0_ms + (n - 1) * dt_ms
        for stamp, pos in self._pos.items():
            if t0_ms < stamp <= end_ms + 0.5:
                i = (stamp - t0_ms) / dt_ms
                if abs(i - round(i)) < 1e-6:
                    out[int(round(i))] = ned_to_thesis_position(pos)
        expected = (n - 1) * dt_ms / period_ms
        if expected < 1 or np.sum(np.isfinite(out[:, 0])) < MIN_TRUTH_FRACTION * expected:
            return None
        return out


@dataclass(frozen=True)
class ActuatorLimits:
    """What counts as a saturated rotor output."""

    rotors: int = 4
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    pwm_margin_us: float = 5.0
    fraction_margin: float = 0.0025


class SaturationMonitor:
    """Per stamp (ms): was any rotor at a limit. ACTUATOR_OUTPUT_STATUS is preferred where sent."""

    def __init__(self, limits: ActuatorLimits = ActuatorLimits()) -> None:
        self.limits = limits
        self._sat: dict[int, bool] = {}
        self._normalized = False

    def feed(self, msg: Any) -> None:
        kind = msg.get_type()
        lim = self.limits
        if kind == "ACTUATOR_OUTPUT_STATUS":        # every lockstep step: plain floats, no arrays
            self._normalized = True
            hi, lo = 1.0 - lim.fraction_margin, lim.fraction_margin
            sat = any(float(v) >= hi or float(v) <= lo for v in msg.actuator[:lim.rotors])
            self._put(int(msg.time_usec) // 1000, sat)
        elif kind == "SERVO_OUTPUT_RAW" and not self._normalized:
            pwm = np.array([getattr(msg, f"servo{i + 1}_raw") for i in range(lim.rotors)], dtype=float)
            if np.all(pwm == 0):
                return                                   # disarmed / outputs off
            sat = bool(np.any(pwm >= lim.pwm_max_us - lim.pwm_margin_us)
                       or np.any(pwm <= lim.pwm_min_us + lim.pwm_margin_us))
            self._put(int(msg.time_usec) // 1000, sat)

    def _put(self, stamp_ms: int, sat: bool) -> None:
        self._sat[stamp_ms] = sat
        if len(self._sat) > 2 * KEEP_MS // 10:
            newest = max(self._sat)
            self._sat = {t: s for t, s in self._sat.items() if t > newest - KEEP_MS}

    def fraction(self, t0_ms: int, t1_ms: int) -> float | None:
        """Saturated fraction of the samples stamped in [t0, t1], or None if there were none."""
        flags = [s for t, s in self._sat.items() if t0_ms <= t <= t1_ms]
        return float(np.mean(flags)) if flags else None


class InfeasibilityWatch:
    """Says once, clearly, when a mission looks beyond the vehicle: its rotors saturated for more
    than ``min_fraction`` of an iteration while the error did not improve on the previous one, or of
    iteration 1 (feedback alone, nothing learned yet) before it was aborted (the heavier vehicle on xy:
    88 % before the position bound), or for more than ``first_fraction`` of a completed iteration 1
    (the heavier vehicle on xy since the rate slew, quad_learner: 64 %; velocity noise alone saturates
    up to 11 % of a take-off's iteration 1, which is not infeasible)."""

    HEAD = "mission looks infeasible for this vehicle"
    # a mission already said infeasible and stretched before it was flown (fly/mission.py fit_to_vehicle): its
    # saturation is still reported, without saying infeasible a second time
    STRETCHED_HEAD = "the slower version is still short of thrust"

    def __init__(self, print_fn: Callable[[str], None], min_fraction: float = 0.05,
                 first_fraction: float = 0.25, head: str = HEAD) -> None:
        self.print, self.min_fraction, self.first_fraction = print_fn, min_fraction, first_fraction
        self.head = head
        self._last_error: float | None = None
        self.reported = False

    def check(self, summary: IterationSummary) -> None:
        err = summary.max_position_error_m
        sat = summary.saturated_fraction
        if summary.aborted:
            if not self.reported and sat is not None and sat > self.min_fraction and summary.k == 1:
                self.reported = True
                self.print(f"{self.head}: rotors saturated {100 * sat:.0f} % of "
                           "iteration 1 on feedback alone before it was aborted")
            return
        if not self.reported and sat is not None and sat > self.first_fraction and summary.k == 1:
            self.reported = True
            self.print(f"{self.head}: rotors saturated {100 * sat:.0f} % of "
                       "iteration 1 on feedback alone; flying on with thrust and tilt limited to what it can do"
                       " (height first)")
        stuck = self._last_error is not None and err >= 0.9 * self._last_error
        if not self.reported and sat is not None and sat > self.min_fraction and stuck:
            self.reported = True
            self.print(f"{self.head}: rotors saturated {100 * sat:.0f} % of iteration "
                       f"{summary.k} and the error stopped improving ({err:.3g} m); flying on with thrust and "
                       "tilt limited to what it can do (height first)")
        self._last_error = err


class NoteOnce:
    """Prints a note the first time one is given (e.g. QuadLearner.repeat_note), then stays quiet."""

    def __init__(self, print_fn: Callable[[str], None]) -> None:
        self.print = print_fn
        self.reported = False

    def check(self, note: str | None) -> None:
        if note is not None and not self.reported:
            self.reported = True
            self.print(note)


class IterationObserver:
    """Annotates each iteration's summary with the true error and the saturated fraction."""

    def __init__(self, desired_pos_m: NDArray[np.float64], dt_ms: float, print_fn: Callable[[str], None],
                 limits: ActuatorLimits = ActuatorLimits(), rate_hz: float | None = None,
                 flush: Callable[[], None] | None = None, stretched: bool = False) -> None:
        """``flush``: what delivers the messages read later (VehicleLink.flush_deferred), before each annotation;
        ``stretched``: the mission was said infeasible and is flown slower (InfeasibilityWatch.STRETCHED_HEAD)."""
        self.desired_pos_m = np.asarray(desired_pos_m, dtype=float)
        self.flush = flush
        self.dt_ms = dt_ms
        # what request_observations asked for (default: every control sample)
        self.period_ms = dt_ms if rate_hz is None else max(dt_ms, 1000.0 / rate_hz)
        self.truth = GroundTruthRecorder()
        self.saturation = SaturationMonitor(limits)
        self.infeasible = InfeasibilityWatch(print_fn, head=InfeasibilityWatch.STRETCHED_HEAD if stretched
                                             else InfeasibilityWatch.HEAD)
        self.print = print_fn
        self._notes: list[NoteOnce] = []

    def feed(self, msg: Any) -> None:
        self.truth.feed(msg)
        self.saturation.feed(msg)

    def annotate(self, summary: IterationSummary, t0_ms: int,
                 notes: Sequence[str | None] = ()) -> IterationSummary:
        """The summary with true_max_position_error_m and saturated_fraction where known; ``notes``: the
        learner's, one per kind and position (e.g. QuadLearner.repeat_note, that the disturbance does not repeat;
        capped_note, that the best table is kept), each kind printed the first time it is not None."""
        if self.flush is not None:
            self.flush()
        while len(self._notes) < len(notes):
            self._notes.append(NoteOnce(self.print))
        for once, note in zip(self._notes, notes, strict=False):
            once.check(note)
        n = len(self.desired_pos_m)
        true = self.truth.true_positions(t0_ms, self.dt_ms, n, self.period_ms) if not summary.aborted else None
        true_err = None if true is None else float(np.nanmax(np.abs(self.desired_pos_m - true)))
        sat = self.saturation.fraction(t0_ms, int(round(t0_ms + (n - 1) * self.dt_ms)))
        out = replace(summary, true_max_position_error_m=true_err, saturated_fraction=sat)
        self.infeasible.check(out)
        return out


def request_observations(link: VehicleLink, rate_hz: float, simulator: bool) -> list[str]:
    """Ask the vehicle for what the observer reads, at ``rate_hz`` (the control rate: the true error is
    then the max over every sample, as the measured one is; at 20 Hz it missed peaks by 1 %, and saved
    only a few per cent of lockstep speed): rotor outputs (and on a simulator its ground truth). A
    vehicle that refuses one is not an error: the report then says nothing about it. Returns the
    warnings (one line each) for what was refused."""
    wanted = [mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW]
    if simulator:
        wanted = [mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, mavlink.MAVLINK_MSG_ID_DEBUG_VECT]
    refused = []
    for msg_id in wanted:
        try:
            link.set_message_interval(msg_id, rate_hz)
        except LinkError as exc:
            refused.append(f"message {msg_id} not streamed ({exc}): the report will not show it")
    link.read_later(frozenset(wanted))          # read per iteration (IterationObserver's flush), not per step
    return refused
