"""The generic ILC engine (eq. 4.10 with some gains zero, SPD eq. 4.84) on simple scalar plants."""
from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from ilc_gcs.learning.laws import LAW_NAMES, PDILC, LawConfig, PDGains, gains_for_law, make_law
from ilc_gcs.learning.memory import IterationMemory
from ilc_gcs.learning.qfilter import QFilter
from ilc_gcs.learning.schedules import BoundedSchedule, LinearSchedule

KP, KD, KP_OFF, KD_OFF = [1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]

# law -> which of (kp_on, kd_on, kp_off, kd_off) are kept
EXPECTED_TERMS = {
    "p_off": (False, False, True, False),
    "d_off": (False, False, False, True),
    "pd_off": (False, False, True, True),
    "p_on": (True, False, False, False),
    "d_on": (False, True, False, False),
    "pd_on": (True, True, False, False),
    "p_onoff": (True, False, True, False),
    "d_onoff": (False, True, False, True),
    "pd_onoff": (True, True, True, True),
    "spd": (True, True, False, False),
    "spd_pd": (True, True, True, True),
}


def test_every_law_name_has_an_expected_pattern() -> None:
    assert set(EXPECTED_TERMS) == set(LAW_NAMES)


@pytest.mark.parametrize("law", sorted(EXPECTED_TERMS))
def test_gains_for_law_zeroes_unused_terms(law: str) -> None:
    g = gains_for_law(law, KP, KD, KP_OFF, KD_OFF)
    given = (KP, KD, KP_OFF, KD_OFF)
    for keep, name, value in zip(EXPECTED_TERMS[law], ("kp_on", "kd_on", "kp_off", "kd_off"), given, strict=True):
        assert getattr(g, name) == (tuple(value) if keep else (0.0, 0.0)), (law, name)


def test_offline_gains_default_to_the_online_ones() -> None:
    g = gains_for_law("pd_onoff", KP, KD)
    assert g.kp_off == tuple(KP) and g.kd_off == tuple(KD)


# ---------------------------------------------------------------- bad configuration

def test_unknown_law_name_is_a_value_error_naming_it() -> None:
    mem = IterationMemory.zeros(np.linspace(0, 1, 11), ("x",))
    with pytest.raises(ValueError, match=r"unknown ILC law 'pid_on'.*known: p_off"):
        gains_for_law("pid_on", [1.0], [1.0])
    with pytest.raises(ValueError, match="unknown ILC law"):
        make_law("spd2", [1.0], [1.0], mem)


def test_gain_vector_longer_than_memory_channels_is_named() -> None:
    mem = IterationMemory.zeros(np.linspace(0, 1, 11), ("x", "y"))
    with pytest.raises(ValueError, match=r"gain vectors have 3 entries but the memory has 2 channels \(x, y\)"):
        make_law("pd_on", [1.0, 1.0, 1.0], [0.5, 0.5, 0.5], mem)
    with pytest.raises(ValueError, match=r"1 entries but the memory has 2 channels"):
        PDILC(gains_for_law("p_off", [1.0], [0.0]), mem)


def test_mismatched_gain_vectors_are_named() -> None:
    with pytest.raises(ValueError, match="kp has 2 entries but kd has 3"):
        gains_for_law("pd_on", [1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="kp_off 3"):
        PDGains(kp_on=(1.0, 2.0), kd_on=(1.0, 2.0), kp_off=(1.0, 2.0, 3.0), kd_off=(1.0, 2.0))
    with pytest.raises(ValueError, match="kd_on contains NaN"):
        PDGains(kp_on=(1.0,), kd_on=(float("nan"),), kp_off=(0.0,), kd_off=(0.0,))


def test_saturation_bounds_of_wrong_length_are_named() -> None:
    mem = IterationMemory.zeros(np.linspace(0, 1, 11), ("x", "y"))
    with pytest.raises(ValueError, match="u_max has 1 entries, expected 2"):
        make_law("pd_on", [1.0, 1.0], [1.0, 1.0], mem, config=LawConfig(u_max=(1.0,)))


def test_input_before_begin_iteration_raises() -> None:
    law = make_law("pd_on", [1.0], [1.0], IterationMemory.zeros(np.linspace(0, 1, 11), ("x",)))
    with pytest.raises(RuntimeError, match="begin_iteration"):
        law.input(0, np.array([1.0]), np.array([0.0]))


# ---------------------------------------------------------------- update arithmetic (eq. 4.10)

def test_pd_pd_update_is_eq_4_10_with_schedule_factor() -> None:
    """u_{k+1} = u_k + s(k)(Kp1 e_{k+1} + Kd1 de_{k+1}) + Kp2 e_k + Kd2 de_k, per channel."""
    t = np.linspace(0, 1, 5)
    mem = IterationMemory.zeros(t, ("a", "b"))
    mem.u[:] = [[1.0, -1.0]] * 5
    mem.e[:] = [[0.5, 0.25]] * 5
    mem.de[:] = [[2.0, 4.0]] * 5
    mem.k = 2
    gains = PDGains(kp_on=(1.0, 2.0), kd_on=(0.1, 0.2), kp_off=(3.0, 5.0), kd_off=(0.5, 0.25))
    law = PDILC(gains, mem, LawConfig(schedule=LinearSchedule()))
    assert law.begin_iteration() == 3.0  # iteration k = 3
    u = law.input(0, np.array([0.2, -0.4]), np.array([1.0, 10.0]))
    expected = np.array([1.0 + 3.0 * (0.2 + 0.1) + 3.0 * 0.5 + 0.5 * 2.0,
                         -1.0 + 3.0 * (-0.8 + 2.0) + 5.0 * 0.25 + 0.25 * 4.0])
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-12)


def test_lead_uses_the_next_samples_stored_error() -> None:
    t = np.linspace(0, 1, 4)
    mem = IterationMemory.zeros(t, ("a",))
    mem.e[:, 0] = [0.0, 1.0, 2.0, 3.0]
    law = PDILC(gains_for_law("p_off", [1.0], [0.0]), mem, LawConfig(lead_samples=1))
    law.begin_iteration()
    ff = [float(law.feedforward(i)[0]) for i in range(4)]
    assert ff == [1.0, 2.0, 3.0, 3.0]  # e_k(t_{i+1}); the last sample repeats


def test_end_iteration_commits_saturated_and_filtered_table() -> None:
    t = np.linspace(0, 1, 201)
    mem = IterationMemory.zeros(t, ("a",))
    cfg = LawConfig(qfilter=QFilter(cutoff_hz=5.0, sample_rate_hz=200.0), u_min=(-0.5,), u_max=(0.5,))
    law = make_law("p_on", [1.0], [0.0], mem, config=cfg)
    law.begin_iteration()
    rng = np.random.default_rng(3)
    applied = []
    for i in range(len(t)):
        e = np.array([np.sin(2 * np.pi * t[i]) + 0.3 * rng.standard_normal()])
        applied.append(law.input(i, e, np.zeros(1))[0])
    law.end_iteration(max_error=1.0)
    raw = np.array(applied)
    assert mem.u.max() <= 0.5 and mem.u.min() >= -0.5
    assert np.sum(np.abs(raw) > 0.5) > 20  # the bounds were active
    # high-frequency content is removed: the stored table is much smoother than what was applied
    assert np.std(np.diff(mem.u[:, 0])) < 0.1 * np.std(np.diff(raw))
    assert mem.k == 1 and mem.history == [1.0] and mem.schedule_factor == 1.0


# ---------------------------------------------------------------- abort / incomplete

def _one_run(law: PDILC, n: int, stop: int | None = None) -> None:
    law.begin_iteration()
    for i in range(n if stop is None else stop):
        law.input(i, np.array([np.sin(i / 7.0), 0.1 * i]), np.array([0.5, -0.5]))


def test_abort_iteration_leaves_memory_bit_identical() -> None:
    t = np.linspace(0, 1, 50)
    mem = IterationMemory.zeros(t, ("x", "y"))
    law = make_law("spd_pd", [1.0, 2.0], [0.3, 0.4], mem, schedule="bounded")
    _one_run(law, 50)
    law.end_iteration(max_error=0.7)
    before = mem.copy()
    _one_run(law, 50, stop=31)
    law.abort_iteration()
    for name in ("t_s", "u", "e", "de"):
        assert np.array_equal(getattr(mem, name), getattr(before, name)), name
        assert getattr(mem, name).tobytes() == getattr(before, name).tobytes()
    assert (mem.k, mem.schedule_factor, mem.last_max_error, mem.history) == \
        (before.k, before.schedule_factor, before.last_max_error, before.history)
    with pytest.raises(RuntimeError, match="begin_iteration"):
        law.end_iteration()
    # a full run after the abort gives what a run without the abort would give
    other = make_law("spd_pd", [1.0, 2.0], [0.3, 0.4], before, schedule="bounded")
    _one_run(law, 50)
    _one_run(other, 50)
    law.end_iteration(0.5)
    other.end_iteration(0.5)
    assert np.array_equal(mem.u, before.u) and mem.k == before.k == 2


def test_end_iteration_with_a_missing_sample_raises_and_keeps_memory() -> None:
    t = np.linspace(0, 1, 20)
    mem = IterationMemory.zeros(t, ("x", "y"))
    law = make_law("pd_on", [1.0, 1.0], [0.1, 0.1], mem)
    law.begin_iteration()
    for i in range(20):
        if i != 13:
            law.input(i, np.ones(2), np.zeros(2))
    with pytest.raises(RuntimeError, match="no input recorded at sample 13"):
        law.end_iteration(1.0)
    assert mem.k == 0 and not mem.u.any() and mem.history == []


# ---------------------------------------------------------------- convergence on a scalar plant

def _sampled_first_order(dt: float, lam: float = 1.0, beta: float = 1.0) -> tuple[float, float]:
    """ZOH discretization of y' = -lam y + beta u: y_{i+1} = a y_i + b u_i (relative degree 1)."""
    a = float(np.exp(-lam * dt))
    return a, beta * (1.0 - a) / lam


def _learn(law: PDILC, yd: np.ndarray, a: float, b: float, dt: float, iterations: int) -> list[float]:
    """Run the plant under the law; online D uses the backward-difference error rate."""
    out = []
    for _ in range(iterations):
        law.begin_iteration()
        y, e_prev, e_max = float(yd[0]), 0.0, 0.0
        for i in range(len(yd)):
            e = yd[i] - y
            de = (e - e_prev) / dt if i else 0.0
            u = float(law.input(i, np.array([e]), np.array([de]))[0])
            e_prev, e_max = e, max(e_max, abs(e))
            y = a * y + b * u
        law.end_iteration(e_max)
        out.append(e_max)
    return out


DT = 1e-3
T_GRID = np.arange(0.0, 1.0 + DT / 2, DT)
YD = 12.0 * T_GRID**2 * (1.0 - T_GRID)  # sec. 4.3's reference


def _online(law_name: str, schedule: str | None, iterations: int) -> list[float]:
    a, b = _sampled_first_order(DT)
    law = make_law(law_name, [5.0], [0.1], IterationMemory.zeros(T_GRID, ("y",)), schedule=schedule)
    return _learn(law, YD, a, b, DT, iterations)


def _iterations_to(errors: list[float], level: float) -> int:
    below = [k for k, e in enumerate(errors, start=1) if e < level]
    return below[0] if below else len(errors) + 1


def test_online_pd_converges_monotonically() -> None:
    err = _online("pd_on", None, 12)
    assert all(e1 < e0 for e0, e1 in pairwise(err)), err
    assert err[0] > 0.5  # iteration 1 is feedback only: a large error
    assert err[-1] < 0.01 and err[-1] < err[0] / 50


def test_spd_converges_in_fewer_iterations_than_pd() -> None:
    pd = _online("pd_on", None, 12)
    spd = _online("spd", "k", 7)  # s(k) = k; the sampled D loop has its limit near s = 10
    assert all(e1 < e0 for e0, e1 in pairwise(spd)), spd
    assert spd[0] == pytest.approx(pd[0], rel=1e-12)  # s(1) = 1: identical first run
    assert _iterations_to(spd, 0.02) + 2 <= _iterations_to(pd, 0.02) <= 12
    assert spd[-1] < 2e-3


def test_bounded_spd_keeps_converging() -> None:
    spd = _online("spd", "bounded", 12)  # s(k) = min(k, 3), frozen once the error < 1 cm
    assert all(e1 < e0 for e0, e1 in pairwise(spd)), spd
    assert spd[-1] < 1e-3


def _offline_p(kp: float, lead: int, iterations: int) -> list[float]:
    """Offline P (eq. 4.3) on y_{i+1} = 0.2 y_i + u_i, so CB = b = 1."""
    t = np.linspace(0.0, 1.0, 50)
    yd = np.sin(np.pi * t) ** 2
    law = make_law("p_off", [kp], [0.0], IterationMemory.zeros(t, ("y",)), config=LawConfig(lead_samples=lead))
    return _learn(law, yd, 0.2, 1.0, 1.0, iterations)


def test_offline_p_with_lead_converges_when_eq_4_4_holds() -> None:
    err = _offline_p(0.8, lead=1, iterations=10)  # |1 - Kp b| = 0.2
    assert all(e1 < e0 for e0, e1 in pairwise(err)), err
    assert err[-1] < 1e-6 * err[0]


def test_offline_p_with_lead_diverges_when_eq_4_4_fails() -> None:
    err = _offline_p(2.5, lead=1, iterations=10)  # |1 - Kp b| = 1.5
    assert all(e1 > e0 for e0, e1 in pairwise(err)), err
    assert err[-1] > 100 * err[0]


def test_offline_p_without_lead_does_not_converge_on_relative_degree_one() -> None:
    """Without the one-sample lead the update is acausal-mismatched: bad-good-bad learning."""
    err = _offline_p(0.8, lead=0, iterations=25)
    assert min(err) < 0.02 and err[-1] > 1.0


# ------------------------------------------------ regression: make_law once dropped an explicit SPD schedule

def test_make_law_keeps_an_explicit_config_schedule_for_spd() -> None:
    mem = IterationMemory.zeros(np.linspace(0, 1, 11), ("x",))
    sched = BoundedSchedule(s_max=2.0)
    law = make_law("spd", [1.0], [1.0], mem, config=LawConfig(schedule=sched))
    assert law.config.schedule == sched


def test_lead_samples_per_channel_and_bad_leads_are_named() -> None:
    mem = IterationMemory.zeros(np.linspace(0, 1, 11), ("a", "b"))
    mem.e[:, 0] = np.arange(11.0)
    mem.e[:, 1] = np.arange(11.0)
    law = PDILC(gains_for_law("p_off", [1.0, 1.0], [0.0, 0.0]), mem, LawConfig(lead_samples=(1, 3)))
    law.begin_iteration()
    assert law.feedforward(2).tolist() == [3.0, 5.0]          # e_k(t+1) on a, e_k(t+3) on b
    assert law.feedforward(10).tolist() == [10.0, 10.0]       # held at the end of the grid
    for bad in (-1, 11, (1,), (1, 2, 3)):
        with pytest.raises(ValueError, match="lead_samples must be"):
            PDILC(gains_for_law("p_off", [1.0, 1.0], [0.0, 0.0]), mem, LawConfig(lead_samples=bad))
