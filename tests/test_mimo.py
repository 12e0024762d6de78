"""Sec. 4.3's MIMO benchmark: the plant as written, and the qualitative claims of Figs. 4-3 and 4-4."""
from __future__ import annotations

import json
import math
from itertools import pairwise
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ilc_gcs.benchmarks.mimo import (
    CONVERGED_LEVEL,
    FIG44_LAWS,
    MimoConfig,
    log_area,
    mimo_report,
    run_mimo,
    simulate_mimo,
)

F0 = 5.0


def _thesis_rhs(t: float, x: np.ndarray, amp: float) -> list[float]:
    """Sec. 4.3's state equation with u = 0, written out independently of the module."""
    a = np.array([[np.sin(x[1]), 1.0 + np.sin(x[0])], [2.0 - 5.0 * t, -3.0 - 2.0 * t]])
    eta = amp * np.array([np.cos(2 * np.pi * F0 * t), 2.0 * np.cos(4 * np.pi * F0 * t)])
    return list(a @ x + eta)


def test_open_loop_run_matches_the_thesis_equations_integrated_by_scipy() -> None:
    """PD offline with K_off = 0 applies u = 0: the first run is the bare plant plus noise."""
    t = np.linspace(0.0, 1.0, 1001)
    sol = solve_ivp(_thesis_rhs, (0.0, 1.0), [0.0, 0.0], t_eval=t, args=(0.5,), method="DOP853",
                    rtol=1e-11, atol=1e-12)
    y1 = 4.0 * sol.y[0] + 0.5 * np.sin(2 * np.pi * F0 * t)
    y2 = sol.y[1] + 2.0 * 0.5 * np.sin(4 * np.pi * F0 * t)
    yd = 12.0 * t**2 * (1.0 - t)
    run = simulate_mimo("pd_off", k_on=0.0, k_off=0.0, alpha0=0.0, iterations=2)
    assert run.e1_max[0] == pytest.approx(np.max(np.abs(yd - y1)), rel=1e-7)
    assert run.e2_max[0] == pytest.approx(np.max(np.abs(yd - y2)), rel=1e-7)
    assert run.e1_max[1] == run.e1_max[0]  # zero gains learn nothing
    assert run.e1_max[0] > 1.0


def test_varying_noise_grows_with_the_iteration_index() -> None:
    """a_k = 0.5 + k alpha0 with k = 0 for the first run: open-loop errors differ from run 2 on."""
    rep = simulate_mimo("pd_off", 0.0, 0.0, alpha0=0.0, iterations=3)
    var = simulate_mimo("pd_off", 0.0, 0.0, alpha0=5.0, iterations=3)
    assert var.e1_max[0] == rep.e1_max[0]
    assert var.e1_max[1] > 3 * rep.e1_max[1] and var.e1_max[2] > 1.5 * var.e1_max[1]  # a_k: 0.5, 5.5, 10.5


def test_zero_order_hold_is_close_to_continuous_feedback() -> None:
    """First run of online D (feedback only): halving dt changes max|e1| by under 2%."""
    fine = simulate_mimo("d_on", 5.0, 0.0, 0.0, 1, MimoConfig(dt_s=5e-4))
    base = simulate_mimo("d_on", 5.0, 0.0, 0.0, 1, MimoConfig(dt_s=1e-3))
    assert base.e1_max[0] == pytest.approx(fine.e1_max[0], rel=0.02)


def test_learned_error_floor_is_the_hold_and_halves_with_dt() -> None:
    """The converged error is a discretization floor, O(dt), not a property of the law."""
    floors = [simulate_mimo("d_on", 10.0, 0.0, 0.0, 5, MimoConfig(dt_s=dt)).e1_max[-1] for dt in (1e-3, 5e-4)]
    assert floors[0] == pytest.approx(2.0 * floors[1], rel=0.05)
    assert floors[0] < 0.03


def test_run_mimo_returns_max_e1_per_iteration() -> None:
    e1 = run_mimo("spd", 1.0, 1.0, 0.0, 3)
    assert e1 == list(simulate_mimo("spd", 1.0, 1.0, 0.0, 3).e1_max) and len(e1) == 3
    assert all(isinstance(v, float) for v in e1) and e1[2] < e1[0] / 10


def test_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="unknown ILC law 'pid'"):
        run_mimo("pid", 1.0, 1.0, 0.0, 3)
    with pytest.raises(ValueError, match="iterations must be >= 1, got 0"):
        run_mimo("pd_on", 1.0, 1.0, 0.0, 0)
    with pytest.raises(ValueError, match="at least 2 iterations"):
        MimoConfig(iterations=1)


# ---------------------------------------------------------------- the report: Figs. 4-3 and 4-4

@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return mimo_report(tmp_path_factory.mktemp("mimo"))


def _series(rows: list[dict], law: str, **match: float) -> list[float]:
    (row,) = [r for r in rows if r["law"] == law and all(r[k] == v for k, v in match.items())]
    return row["e1_max"]


def test_report_is_json_and_writes_two_pngs(report: dict) -> None:
    again = json.loads(json.dumps(report))
    assert again["checks"] == report["checks"]
    assert len(report["fig4_3"]) == 6 and len(report["fig4_4"]) == 8
    for path in report["figures"].values():
        img = mpimg.imread(Path(path))
        assert img.shape[0] > 400 and img.shape[1] > 800
        assert img[..., :3].std() > 0.05  # not a blank canvas


def test_d_type_beats_p_type_online_at_every_gain(report: dict) -> None:
    """Fig. 4-3: D-type converges much faster, with less maximum error in every iteration."""
    for k_on in (1.0, 5.0, 10.0):
        p = _series(report["fig4_3"], "p_on", k_on=k_on)
        d = _series(report["fig4_3"], "d_on", k_on=k_on)
        assert all(dk < pk for dk, pk in zip(d, p, strict=True)), k_on
        assert d[-1] < CONVERGED_LEVEL < p[-1]
    assert report["checks"]["d_below_p_every_iteration"] is True


def test_small_gain_p_type_is_not_monotone(report: dict) -> None:
    """Fig. 4-3: 'P-type alone cannot achieve monotonic convergence with gains chosen too small'."""
    p = _series(report["fig4_3"], "p_on", k_on=1.0)
    assert any(b > a for a, b in pairwise(p))


def test_higher_k_on_converges_faster(report: dict) -> None:
    for law in ("p_on", "d_on"):
        areas = [log_area(_series(report["fig4_3"], law, k_on=k)) for k in (1.0, 5.0, 10.0)]
        assert areas[0] > areas[1] > areas[2], (law, areas)
        finals = [_series(report["fig4_3"], law, k_on=k)[0] for k in (1.0, 5.0, 10.0)]
        assert finals[0] > finals[1] > finals[2]  # already in the feedback-only first run
    assert report["checks"]["higher_k_on_faster_p"] and report["checks"]["higher_k_on_faster_d"]


def test_pd_offline_is_the_worst_of_the_pd_family(report: dict) -> None:
    rows = report["fig4_4"]
    off = _series(rows, "pd_off", alpha0=0.0)
    for law in ("pd_on", "pd_onoff", "spd"):
        other = _series(rows, law, alpha0=0.0)
        assert max(off) > 2 * max(other) and log_area(off) > log_area(other) + 0.5
        assert _series(rows, "pd_off", alpha0=5.0)[-1] > _series(rows, law, alpha0=5.0)[-1]
    assert any(b > a for a, b in pairwise(off))  # 'bad-good-bad' learning (sec. 4.1.2)
    assert report["checks"]["pd_off_worst"] is True


def test_spd_converges_fastest_at_the_base_gain(report: dict) -> None:
    rows = report["fig4_4"]
    for alpha0 in (0.0, 5.0):
        spd = log_area(_series(rows, "spd", alpha0=alpha0))
        for law in ("pd_off", "pd_on", "pd_onoff"):
            assert spd < log_area(_series(rows, law, alpha0=alpha0)), (alpha0, law)
    assert report["checks"]["spd_fastest"] and report["checks"]["spd_fastest_varying_noise"]
    assert report["config"]["fig44_k_on"] == 1.0


def test_spd_not_fastest_at_every_k_on_is_reported(report: dict) -> None:
    """At K_on = 5 the offline term with the optimal K_off = 1 (K_doff CB = I) beats s(k) = k:
    our faithful implementation does not show SPD fastest there, and the report says so."""
    areas = report["log_area_by_k_on_repetitive"]
    assert set(areas) == {"1", "5", "10"} and all(set(a) == set(FIG44_LAWS) for a in areas.values())
    assert areas["5"]["pd_onoff"] < areas["5"]["spd"]
    assert report["checks"]["spd_fastest_at_every_k_on"] is False
    assert report["all_checks_hold"] is False
    assert "sensitivity" in report["check_meaning"]["spd_fastest_at_every_k_on"]


def test_varying_noise_gives_larger_errors(report: dict) -> None:
    rows = report["fig4_4"]
    for law in FIG44_LAWS:
        rep, var = _series(rows, law, alpha0=0.0), _series(rows, law, alpha0=5.0)
        assert rep[0] == var[0]  # same noise in the first run (k = 0)
        assert all(v > 2 * r for v, r in zip(var[1:], rep[1:], strict=True)), law
        assert var[-1] > 10 * rep[-1], law
    assert report["checks"]["varying_noise_larger"] is True


def test_repetitive_noise_is_learned_down_to_the_floor(report: dict) -> None:
    """Repetitive noise is rejected by learning: every PD-family law ends within 10% of one floor."""
    finals = [_series(report["fig4_4"], law, alpha0=0.0)[-1] for law in FIG44_LAWS]
    assert max(finals) < 1.1 * min(finals) and max(finals) < 0.03
    assert all(math.isfinite(v) for v in finals)
