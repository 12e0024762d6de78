"""IterationMemory <-> IterationRecord (ilc_gcs.memory.sync): exact round trip, warm start, refusals.

The memory comes from a real learner flown in process (take-off, eq. 5.2 disturbance), so the
schedule state, the errors and the clipped inputs are what the ground station really stores.
"""
from __future__ import annotations

import numpy as np
import pytest

from ilc_gcs.fly.mission import place_mission
from ilc_gcs.learning.quad_learner import CHANNELS, LearnerConfig, QuadLearner
from ilc_gcs.memory.sync import (
    CHANNEL_UNITS,
    MemoryMismatchError,
    RecordContext,
    memory_from_record,
    warm_memory_from_record,
)
from ilc_gcs.missions import get_mission
from ilc_gcs.runner.inprocess import InProcessRunner, PlantSetup
from protocol.records import IterationRecord, decode_record, encode_record
from protocol.summary import IterationSummary
from sitl_plant.params import OS4

pytestmark = pytest.mark.timeout(120)
CFG = LearnerConfig(law="spd", max_specific_thrust_m_s2=9.81 / OS4.hover_thrust_fraction)


def _context(mission: str = "takeoff", vehicle: str = "q1") -> RecordContext:
    return RecordContext(vehicle, mission, "spd", {"kp_on": [1.0] * 5}, {"name": "bounded", "s_max": 3.0},
                         {"name": mission, "duration_s": 5.0}, {"profile": "plant"})


def _flown(iterations: int) -> tuple[QuadLearner, InProcessRunner, object]:
    traj = place_mission(get_mission("takeoff"), "auto", 0.01)
    learner = QuadLearner(traj, CFG)
    runner = InProcessRunner(learner, traj.initial_pos_m, PlantSetup(disturbance="repetitive"), CFG.control_rate_hz)
    last = [runner.run_iteration() for _ in range(iterations)][-1]
    return learner, runner, last


def _same(a, b) -> None:  # type: ignore[no-untyped-def]
    assert a.channels == b.channels and a.k == b.k
    assert a.schedule_factor == b.schedule_factor and a.last_max_error == b.last_max_error
    assert a.history == b.history
    for name in ("t_s", "u", "e", "de"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_round_trip_restores_the_memory_bit_for_bit_and_the_next_iteration_is_the_same() -> None:
    learner, runner, last = _flown(2)
    mem = learner.memory
    assert mem.k == 2 and mem.schedule_factor == 2.0 and len(mem.history) == 2
    assert np.any(mem.e != 0) and np.any(mem.de != 0)
    record = _context().record(mem, last.outcome.summary)
    assert record.units["u1"] == "m/s^2" and record.units["e_u1"] == "m" and record.units["de_dux"] == "m/s^2"
    assert set(record.inputs) == set(CHANNELS) and len(record.errors) == 2 * len(CHANNELS)
    back = decode_record(encode_record(record))
    restored = memory_from_record(back, CHANNELS, mem.t_s)
    _same(restored, mem)
    assert restored.u.flags.writeable                   # the law can keep learning in it
    # the original learner and one resumed from the record fly the same iteration 3
    traj = place_mission(get_mission("takeoff"), "auto", 0.01)
    resumed = QuadLearner(traj, CFG, restored)
    other = InProcessRunner(resumed, traj.initial_pos_m, PlantSetup(disturbance="repetitive"), CFG.control_rate_hz)
    a, b = runner.run_iteration(), other.run_iteration()
    assert a.outcome.summary.k == b.outcome.summary.k == 3
    print(f"iteration 3 max error: continued {a.outcome.summary.max_position_error_m:.6e} m, "
          f"resumed {b.outcome.summary.max_position_error_m:.6e} m")
    assert b.outcome.summary.max_position_error_m == a.outcome.summary.max_position_error_m
    _same(resumed.memory, learner.memory)


def test_warm_start_copies_only_the_learned_inputs() -> None:
    learner, _, last = _flown(2)
    record = decode_record(encode_record(_context().record(learner.memory, last.outcome.summary)))
    warm = warm_memory_from_record(record, CHANNELS, learner.memory.t_s)
    assert warm.u.tobytes() == learner.memory.u.tobytes()
    assert warm.k == 0 and warm.schedule_factor is None and warm.last_max_error is None and warm.history == []
    assert not warm.e.any() and not warm.de.any()


def _synthetic(n: int = 11, units: dict[str, str] | None = None, inputs: tuple[str, ...] = CHANNELS,
               loop: str = "position") -> IterationRecord:
    t = np.arange(n) * 0.01
    errors = {f"{p}_{ch}": np.zeros(n) for ch in inputs for p in ("e", "de")}
    default = {"t_s": "s", **{ch: CHANNEL_UNITS[ch][0] for ch in inputs if ch in CHANNEL_UNITS},
               **{f"e_{ch}": CHANNEL_UNITS[ch][1] for ch in inputs if ch in CHANNEL_UNITS},
               **{f"de_{ch}": CHANNEL_UNITS[ch][2] for ch in inputs if ch in CHANNEL_UNITS}}
    return IterationRecord("q1", "takeoff", 1, "spd", {}, {"factor": 1.0, "last_max_error_m": 0.1, "history_m": [0.1]},
                           t, {ch: np.ones(n) for ch in inputs}, errors, IterationSummary(1, .1, .1, .1, 1, 1, 1, 1, 1),
                           {}, {}, loop=loop, units={**default, **(units or {})})


def test_records_that_do_not_fit_are_refused_with_the_reason() -> None:
    t = np.arange(11) * 0.01
    memory_from_record(_synthetic(), CHANNELS, t)       # the control: this one fits
    with pytest.raises(MemoryMismatchError, match="u1 is in rad\\^2/s\\^2, this learner uses m/s\\^2"):
        memory_from_record(_synthetic(units={"u1": "rad^2/s^2"}), CHANNELS, t)
    with pytest.raises(MemoryMismatchError, match="grid of 11 samples .* this mission's grid has 12"):
        warm_memory_from_record(_synthetic(), CHANNELS, np.arange(12) * 0.01)
    with pytest.raises(MemoryMismatchError, match="has inputs \\('u1', 'ux'\\)"):
        warm_memory_from_record(_synthetic(inputs=("u1", "ux")), CHANNELS, t)
    with pytest.raises(MemoryMismatchError, match="attitude-loop record"):
        memory_from_record(_synthetic(loop="attitude"), CHANNELS, t)
    bad_schedule = _synthetic()
    object.__setattr__(bad_schedule, "schedule", {"factor": "3", "last_max_error_m": None, "history_m": []})
    with pytest.raises(MemoryMismatchError, match="schedule factor must be a finite number"):
        memory_from_record(bad_schedule, CHANNELS, t)


def test_resume_is_refused_on_another_trajectory_with_the_same_grid() -> None:
    from ilc_gcs.memory.sync import check_same_trajectory, trajectory_digest
    from ilc_gcs.missions.base import time_grid

    t = time_grid(5.0, 0.01)
    takeoff, landing = get_mission("takeoff"), get_mission("landing")       # both 5 s: the same grid
    assert trajectory_digest(takeoff, t) == trajectory_digest(get_mission("takeoff"), t)
    assert trajectory_digest(takeoff, t) != trajectory_digest(landing, t)
    learner, _, flown = _flown(1)
    ctx = RecordContext("q1", "takeoff", "spd", {"kp_on": [1.0] * 5}, {"name": "bounded"},
                        {"trajectory_sha256": trajectory_digest(takeoff, learner.grid_t_s)}, {})
    record = ctx.record(learner.memory, flown.outcome.summary)
    check_same_trajectory(record, trajectory_digest(takeoff, learner.grid_t_s))        # same path: fine
    with pytest.raises(MemoryMismatchError, match="learned on another trajectory"):
        check_same_trajectory(record, trajectory_digest(landing, learner.grid_t_s))
