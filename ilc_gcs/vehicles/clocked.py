"""Real-time stepping clocked by the vehicle's own time (time_boot_ms), not by the ground station's loop count.

Why: pacing setpoints by the GCS's monotonic clock and taking "the newest telemetry" pairs grid
sample i with whatever state is newest when the GCS wakes. When the GCS's wake-up sits near the
vehicle's tick, scheduling jitter of a millisecond pairs sample i with the state at t_(i+1) now and
then; a stall of more than five periods made the old stepper re-anchor and lose samples for good.
Either way the error e = p_d(t_i) - p(t_(i+1)) is off by v * T (37 mm at the take-off's 3.7 m/s),
the PD feedback answers that phantom error with a thrust spike, and the learner stores the spike:
the error grew from iteration to iteration (measured: docs/gcs_gains.md, "Real-time vehicles").

Here sample n of a run is the vehicle's state stamped anchor + n T: after each setpoint the stepper
waits for the ATTITUDE and LOCAL_POSITION_NED nearest that stamp (within T; each type on its own,
so vehicles that stamp them differently still pair; the nearest within one period once a message
at or after the stamp has come, since vehicles on their own tick, PX4 SIH's 4 ms grid for one, rarely
stamp t0 + n T exactly), keeping a short history so that a GCS that
fell behind catches up on the states it missed instead of skipping them. The setpoint then goes
out right after the vehicle's tick, a whole period before the next one: the vehicle's clock paces
the loop, at any speedup. The stepper waits for a stamp as long as the vehicle's clock has not
passed it (a SITL that stalls on a busy machine has not used that time either), bounded by
``state_timeout_s``; if the clock went past it (lost datagrams, a stream slower than the control
rate), the newest state is used, extrapolated to the stamp by its velocity, and counted
(``late_steps``, warned once, reported per iteration).
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import replace
from typing import Any, Callable

from protocol.types import VehicleState, vec3

from ..link import VehicleLink
from ..link.state import StateAssembler

HISTORY = 128           # messages kept per type (1.28 s at 100 Hz)
DRAIN_MAX = 400
LATENCY_WINDOW = 50     # steps (0.5 s at 100 Hz) over which the setpoints' latency is averaged (max_mean_behind_ms)
GRID_STREAK = 20        # samples resolved at their exact stamps in a row: the vehicle stamps on our grid
REORDER_WAIT_S = 0.02   # wall time such a vehicle's sample is waited for once a neighbour of it came first


class VehicleClockStepper:
    """Setpoints at the control rate; sample n is the vehicle's state at anchor + n T (vehicle time)."""

    def __init__(self, link: VehicleLink, control_rate_hz: float, state_timeout_s: float = 1.0,
                 bias_tau_s: float | None = None, bias_window_s: float = 0.5,
                 latency_window: int = LATENCY_WINDOW, reorder_wait_s: float = REORDER_WAIT_S) -> None:
        self.link = link
        self.dt_s = 1.0 / control_rate_hz
        self.dt_ms = 1000.0 / control_rate_hz
        self.state_timeout_s = state_timeout_s
        self._att: deque[tuple[int, float, Any]] = deque(maxlen=HISTORY)     # (stamp ms, arrival, msg)
        self._pos: deque[tuple[int, float, Any]] = deque(maxlen=HISTORY)
        self._anchor_ms: float | None = None
        self._n = 0
        self.late_steps = 0
        self.steps = 0
        self.velocity_bias_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.guard: Callable[[VehicleState], None] | None = None    # called on every stepped state (safety)
        # bias_tau_s: track the velocity bias continuously (mean reported velocity minus the position's own
        # speed over bias_window_s, low-passed with this time constant): for estimates whose velocity and
        # position disagree for seconds (PX4 SIH); None: only the settle windows' estimate (profiles)
        self.bias_tau_s = bias_tau_s
        self.bias_window_ms = bias_window_s * 1e3
        self._late_warned = False
        # the most the vehicle's clock was ahead of the sample a setpoint was for, since the last anchor (ms):
        # a SITL catching up after a CPU stall flies that long on the previous setpoint
        self.max_behind_ms = 0.0
        # the setpoints' latency (how far the vehicle's clock was ahead of each one's sample, ms) averaged over
        # the last latency_window steps, its largest value since the last anchor: a latency held for a few
        # tenths of a second eats the outer loop's phase margin (z: runner.py, gains.z_delay_budget_s), where a
        # single late setpoint is only a bounded disturbance
        self.latency_window = latency_window
        self._latencies: deque[float] = deque(maxlen=latency_window)
        self.max_mean_behind_ms = 0.0
        # the longest wall time a step waited for its state since the last anchor (s), and the vehicle stamp it
        # waited for (ms): a vehicle whose clock or telemetry stalled (a SITL that lost the CPU: PX4 SIH stopped
        # sending 0.45 s into an xy iteration on a loaded machine, session 4) leaves the ground station waiting
        self.max_wait_s = 0.0
        self.max_wait_stamp_ms = 0.0
        # catch_up_ms (set while flying back or hovering, not in an iteration): when the vehicle's clock is
        # more than this ahead of the next sample, skip to its newest state instead of replaying the history
        # (a ground station that fell behind a SITL at x5 flew a fly-back on states 1-2 s old and put
        # ArduCopter into the ground at 2.3 m/s, session 4); ``skips`` counts the jumps
        self.catch_up_ms: float | None = None
        self.skips = 0
        self._exact_streak = 0
        self.reorder_wait_s = reorder_wait_s
        self.neighbour_steps = 0    # grid-stamped samples taken from a neighbour stamp (theirs never came)

    # ----- receiving -----
    def _record(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "ATTITUDE":
            self._att.append((int(msg.time_boot_ms), time.monotonic(), msg))
        elif kind == "LOCAL_POSITION_NED":
            self._pos.append((int(msg.time_boot_ms), time.monotonic(), msg))

    def _poll(self, timeout_s: float) -> None:
        msg = self.link.poll(timeout_s)
        if msg is not None:
            self._record(msg)

    def drain(self) -> None:
        """Take in every message waiting on the link (the newest state becomes link.state's)."""
        self._drain()

    def _drain(self) -> None:
        for _ in range(DRAIN_MAX):
            msg = self.link.poll(0.0)
            if msg is None:
                break
            self._record(msg)
        # messages received by others' polls (commands, parameter reads) still reached link.state
        # (a plant's reset re-stamps: the state after it can carry the stamp of the last one before it)
        st = self.link.state
        for history, msg in ((self._att, st.attitude), (self._pos, st.position)):
            if msg is not None and (not history or (int(msg.time_boot_ms) >= history[-1][0]
                                                    and msg is not history[-1][2])):
                history.append((int(msg.time_boot_ms), time.monotonic(), msg))

    @staticmethod
    def _nearest(history: deque[tuple[int, float, Any]], target_ms: float,
                 tol_ms: float) -> tuple[int, float, Any] | None:
        best = None
        for item in history:            # on a tie the later arrival wins (the state after a reset)
            d = abs(item[0] - target_ms)
            if d <= tol_ms and (best is None or d <= abs(best[0] - target_ms)):
                best = item
        return best

    @classmethod
    def _resolved(cls, history: deque[tuple[int, float, Any]], target_ms: float,
                  tol_ms: float) -> tuple[int, float, Any] | None:
        """The message nearest target_ms (within tol_ms), once the stream has reached target_ms (a later
        message could be nearer until then); None while waiting."""
        if not history or history[-1][0] < target_ms:
            return None
        return cls._nearest(history, target_ms, tol_ms)

    def _state(self, att: Any, pos: Any) -> VehicleState:
        sa = StateAssembler()
        sa.attitude, sa.position, sa.t0_ms = att, pos, self.link.state.t0_ms
        return self.debiased(sa.state())

    def debiased(self, state: VehicleState) -> VehicleState:
        """The state with the estimated velocity bias (``velocity_bias_ned_m_s``) removed."""
        b = self.velocity_bias_ned_m_s
        if not any(b):
            return state
        return replace(state, vn_m_s=state.vn_m_s - b[0], ve_m_s=state.ve_m_s - b[1], vd_m_s=state.vd_m_s - b[2])

    # ----- the Stepper protocol -----
    def current(self) -> VehicleState:
        """The state at the current sample's stamp if it is known, else the newest pair."""
        if self._anchor_ms is not None:
            self._drain()
            target = self._anchor_ms + self._n * self.dt_ms
            a, p = self._nearest(self._att, target, self.dt_ms / 2), self._nearest(self._pos, target, self.dt_ms / 2)
            if a is not None and p is not None:
                return self._state(a[2], p[2])
        return self.current_newest()

    def anchor(self, state: VehicleState | None = None) -> VehicleState:
        """Make the newest pair (or ``state``'s stamp) sample 0 of the vehicle-time grid; returns that state."""
        link = self.link
        if state is None:
            self._drain()
            state = self.current()
        self._anchor_ms = float(round(state.t_s * 1e3) + link.state.t0_ms)
        self._n = 0
        self.max_behind_ms = 0.0
        self._latencies.clear()
        self.max_mean_behind_ms = 0.0
        self.max_wait_s = 0.0
        self.max_wait_stamp_ms = 0.0
        # forget what came before: after our plant's reset a stale message can carry the same stamp as a new one
        self._att.clear()
        self._pos.clear()
        st = link.state
        for history, msg in ((self._att, st.attitude), (self._pos, st.position)):
            if msg is not None:
                history.append((int(msg.time_boot_ms), time.monotonic(), msg))
        return state

    @property
    def anchor_ms(self) -> float | None:
        """The vehicle stamp (time_boot_ms) of sample 0 of the current grid, None before the first anchor."""
        return self._anchor_ms

    @property
    def sample_stamp_ms(self) -> int:
        """The vehicle stamp (time_boot_ms) of the current sample."""
        if self._anchor_ms is None:
            raise RuntimeError("the stepper has no vehicle-time anchor yet")
        return int(round(self._anchor_ms + self._n * self.dt_ms))

    def step(self, roll_rad: float, pitch_rad: float, yaw_rad: float,
             rates_frd_rad_s: tuple[float, float, float] | None, thrust_norm: float) -> VehicleState:
        return self.step_with(lambda: self.link.send_attitude_target(roll_rad, pitch_rad, yaw_rad, rates_frd_rad_s,
                                                                     thrust_norm))

    def step_with(self, send: Callable[[], None]) -> VehicleState:
        """One control period whose setpoint ``send()`` puts on the link (an attitude target, or a position
        target for a fly-back on the vehicle's own position controller); the state at the next stamp."""
        link = self.link
        if self._anchor_ms is None:
            self.anchor()
        assert self._anchor_ms is not None
        newest = max(self._att[-1][0] if self._att else -1, self._pos[-1][0] if self._pos else -1)
        behind_ms = newest - (self._anchor_ms + self._n * self.dt_ms)
        self.max_behind_ms = max(self.max_behind_ms, behind_ms)
        self._note_latency(behind_ms)
        send()
        self.steps += 1
        self._n += 1
        target = self._anchor_ms + self._n * self.dt_ms
        if self.catch_up_ms is not None:
            self._drain()
            newest = max(self._att[-1][0] if self._att else -1, self._pos[-1][0] if self._pos else -1)
            if newest > target + self.catch_up_ms:
                self._anchor_ms += newest - target
                target = float(newest)
                self.skips += 1
        tol = self.dt_ms    # vehicles on their own tick (PX4 SIH: 4 ms grid, 8-16 ms apart) rarely stamp t exactly
        # wait as long as the vehicle's clock has not passed the stamp: a SITL that stalls (a busy machine, a
        # speedup it cannot keep) has not used that time either; bounded by state_timeout_s of wall time
        start = time.monotonic()
        deadline = start + self.state_timeout_s
        while True:
            self._drain()
            a, p = self._resolved(self._att, target, tol), self._resolved(self._pos, target, tol)
            exact_wait = a is not None and p is not None and self._wait_for_exact(a[0], p[0], target, start)
            if a is not None and p is not None and not exact_wait:
                self._waited(start, target)
                self._note_behind(target)
                self._track_bias(p[0])
                return self._guarded(self._state(a[2], p[2]))
            newest = max(self._att[-1][0] if self._att else -1, self._pos[-1][0] if self._pos else -1)
            if newest > target + tol and not exact_wait:
                break                                   # the vehicle's clock passed it: that stamp was lost
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._poll(min(left, self.dt_s))
        self._waited(start, target)
        self._note_behind(target)
        self.late_steps += 1
        if not self._late_warned:
            self._late_warned = True
            link.warn(f"no telemetry stamped {target:.0f} ms (the vehicle's clock went past it, or nothing came "
                      f"within {self.state_timeout_s:g} s): using the newest, extrapolated to that stamp (counted)")
        return self._guarded(self._extrapolated(target))

    def _wait_for_exact(self, att_ms: int, pos_ms: int, target_ms: float, start_s: float) -> bool:
        """True while a vehicle that stamps on our grid (the last GRID_STREAK samples resolved at their exact
        stamps: our plant) has sent a neighbour of the sample, exactly one period off, but not the sample itself,
        for at most reorder_wait_s of wall time: a link with jitter delivers a later datagram first (a take-off at
        3.75 m/s read a single sample 37.5 mm off through 20 +- 5 ms, session 7). A stamp off by anything else is
        a vehicle whose clock slipped against our grid, not a reordered datagram: ArduCopter's stamps step 10 ms
        and now and then 11, and waiting there held every setpoint 20 ms of wall time, 100 ms of vehicle time at
        x5 (session 11). Vehicles on their own tick (PX4 SIH: 4 ms grid) never have the streak."""
        if att_ms == target_ms and pos_ms == target_ms:
            self._exact_streak += 1
            return False
        on_grid = all(min(abs(s - target_ms), abs(abs(s - target_ms) - self.dt_ms)) < 0.5 for s in (att_ms, pos_ms))
        if on_grid and self._exact_streak >= GRID_STREAK and time.monotonic() - start_s < self.reorder_wait_s:
            return True
        if on_grid and self._exact_streak >= GRID_STREAK:
            self.neighbour_steps += 1       # it never came (lost): the neighbour it is, as before
        self._exact_streak = 0
        return False

    def _note_latency(self, behind_ms: float) -> None:
        lat = self._latencies
        lat.append(max(0.0, behind_ms))
        if len(lat) == lat.maxlen:
            self.max_mean_behind_ms = max(self.max_mean_behind_ms, sum(lat) / len(lat))

    def _note_behind(self, target_ms: float) -> None:
        """max_behind_ms also from what came in while waiting for the state at target_ms: a ground station that
        stalled finds the vehicle seconds ahead here, one step before its next setpoint would show it, and the
        runner stops the iteration before the state (old, or extrapolated across the stall) is judged against the
        reference (ArduCopter x5 at load 9: a 2.9 s stall held by GUID_TIMEOUT, then a 3.4 m 'position error')."""
        newest = max(self._att[-1][0] if self._att else -1, self._pos[-1][0] if self._pos else -1)
        self.max_behind_ms = max(self.max_behind_ms, newest - target_ms)

    def _waited(self, start_s: float, target_ms: float) -> None:
        waited = time.monotonic() - start_s
        if waited > self.max_wait_s:
            self.max_wait_s, self.max_wait_stamp_ms = waited, target_ms

    def _track_bias(self, stamp_ms: int) -> None:
        if self.bias_tau_s is None:
            return
        window = [m for t, _, m in self._pos if stamp_ms - self.bias_window_ms <= t <= stamp_ms]
        if len(window) < 3:
            return
        span_s = (int(window[-1].time_boot_ms) - int(window[0].time_boot_ms)) * 1e-3
        if span_s < 0.5 * self.bias_window_ms * 1e-3:
            return
        first, last = window[0], window[-1]
        speed = ((last.x - first.x) / span_s, (last.y - first.y) / span_s, (last.z - first.z) / span_s)
        mean_v = [sum(getattr(m, k) for m in window) / len(window) for k in ("vx", "vy", "vz")]
        k = min(1.0, self.dt_s / self.bias_tau_s)
        self.velocity_bias_ned_m_s = vec3(b + k * ((v - s) - b) for b, v, s in
                                          zip(self.velocity_bias_ned_m_s, mean_v, speed, strict=True))

    def _extrapolated(self, target_ms: float) -> VehicleState:
        """The newest pair with its position moved by velocity x (target - its stamp): a state a few
        periods off its stamp reads v dt of phantom error, which the feedback would answer with a spike."""
        state = self.current_newest()
        pos = self.link.state.position
        dt_s = (target_ms - int(pos.time_boot_ms)) * 1e-3
        return replace(state, t_s=(target_ms - self.link.state.t0_ms) * 1e-3,
                       north_m=state.north_m + state.vn_m_s * dt_s,
                       east_m=state.east_m + state.ve_m_s * dt_s, down_m=state.down_m + state.vd_m_s * dt_s)

    def _guarded(self, state: VehicleState) -> VehicleState:
        if self.guard is not None:
            self.guard(state)
        return state

    def current_newest(self) -> VehicleState:
        """The newest ATTITUDE + LOCAL_POSITION_NED pair (link.state), whatever its stamp."""
        link = self.link
        link.wait_for_telemetry(self.state_timeout_s)
        return self.debiased(link.state.state())
