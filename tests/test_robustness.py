"""Issue 10, "What it must show": real sitl-plant and ilc-gcs processes in lockstep over UDP, eq. 5.2
on unless said otherwise. The true error comes from the plant's sim-only ground truth (DEBUG_VECT
TRUTH_NED), never from the noisy measurement.

CI budget (measured 4 min 30 s for this file, 14 passed, 3 xfailed, on the shared 2-core machine under load, five
engineers running tests; session 6: the velocity-noise xfail passes): the noise claim over 50 iterations on the
take-off, over 12 iterations (the "by iteration 10" part) on the other four missions; the random disturbance over 30
iterations on take-off, landing, xy and xy_long (the translations add about 50 s; the heading xfail became the
heading test, 12 s less). Everything over all missions and 50 iterations: scripts/bench_robustness.py.
Where a target is not reached the test is a strict xfail whose reason gives the figure measured.
Session 5: the heavier vehicle's xy now flies (8 iterations, shared by two tests); session 6: xy_long too
(5 iterations); session 7: the heavier vehicle's circle and take-off are flown slower (missions/time_scaled.py):
the circle 7 iterations at x1.5 (about 35 s at load 2-4, shared by two tests; was an 8 s abort), the take-off
at x2 (10 s of flight per iteration, was 5). The whole file, session 7: 21 passed, 2 xfailed in 7 min 29 s, -n 0,
load rising 2.4 -> 11.8 during the run. Session 7 (velocity noise): the take-off and the landing over 12
iterations with 1 cm/s of velocity noise, xy_long and the circle as strict xfails (the circle aborts in its
iteration 1, a few seconds); the claim over 50 iterations on all five: bench_robustness.py --only noise+velocity.
Session 8: the heavier vehicle's xy is flown x2, xy_long x2.25 and the circle x3 (the tilt test of
missions/time_scaled.py): the circle's fixture is 7 iterations of 60 s of flight (was 30 s), xy 8 of 10 s (was 5),
xy_long 5 of 22.5 s (was 15); the heavier-vehicle tests (-k heavier, -n 0): 8 passed in 179 s at load 12-13
(about 110 s at load 5.6-7.8); the rest of the file after main's 2026-12-23 merges: 17 passed, 2 xfailed in
6 min 38 s at load 5.4-7.6. Session 13: the velocity-noise claim over 50 iterations on all five missions (about 75 s of
wall time together, quiet; was 12 iterations on four and 20 on xy).
"""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from gcs_process import free_udp_port, gcs_command, start_plant, stop

pytestmark = pytest.mark.timeout(300)
EQ52 = ["--clock", "lockstep", "--disturbance", "repetitive"]
NOISE = ["--noise-pos-m", "0.005", "--noise-att-rad", "0.0035"]          # 5 mm, 0.2 deg
HEAVY = ["--param", "MDL_MASS_KG=0.676", "--param", "MDL_IXX=0.007474", "--param", "MDL_IYY=0.00747",
         "--param", "MDL_IZZ=0.013452"]                                   # mass +30 %, inertia +20 %


def fly(tmp_path: Path, plant: list[str], mission: str, iterations: int, config: str = "",
        timeout_s: float = 240.0) -> tuple[list[dict], str]:
    """Plant + ground station; the report's iterations and the ground station's stdout."""
    port = free_udp_port()
    report = tmp_path / f"{mission}.json"
    extra = []
    if config:
        (tmp_path / "gcs.toml").write_text(config)
        extra = ["--config", str(tmp_path / "gcs.toml")]
    proc = start_plant(port, plant, max_wall_s=timeout_s + 30)
    try:
        run = subprocess.run(gcs_command(port, ["--mission", mission, "--iterations", str(iterations),
                                                "--json", str(report), *extra]),
                             capture_output=True, text=True, timeout=timeout_s)
    finally:
        stop(proc)
    assert run.returncode in (0, 1), f"ilc-gcs failed ({run.returncode}):\n{run.stdout}\n{run.stderr}"
    return json.loads(report.read_text())["iterations"], run.stdout


def true_errors(its: list[dict]) -> list[float]:
    assert all(it["true_max_position_error_m"] is not None for it in its if not it["aborted"])
    return [it["true_max_position_error_m"] for it in its]


def test_noise_take_off_50_iterations_no_abort_no_creep(tmp_path: Path) -> None:
    its, out = fly(tmp_path, [*EQ52, *NOISE], "takeoff", 50)
    assert len(its) == 50 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e[9:]) < 5e-3, e                         # true error below 5 mm by iteration 10
    assert max(e[40:50]) <= 1.25 * max(e[10:20]), e     # no creep
    assert e[0] > 1e-2                                  # iteration 1 had work to do
    assert "true |e|" in out


@pytest.mark.parametrize("mission", ["landing", "xy", "xy_long", "circle"])
def test_noise_other_missions_true_error_below_5_mm_by_iteration_10(tmp_path: Path, mission: str) -> None:
    its, _ = fly(tmp_path, [*EQ52, *NOISE], mission, 12)
    assert len(its) == 12 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e[9:]) < 5e-3, e


@pytest.fixture(scope="module")
def velocity_noise_xy(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """xy with 1 cm/s of velocity noise on top of 5 mm, 0.2 deg: one flight of 50 iterations (issue 10's count;
    about 8 s of wall time) for both tests (12 iterations once passed by chance: 10-12 at 4.1-4.6 mm, 14 at 8.7)."""
    its, _ = fly(tmp_path_factory.mktemp("velnoise"), [*EQ52, *NOISE, "--noise-vel-m-s", "0.01"], "xy", 50,
                 timeout_s=600.0)
    return its


def _noise_claim(its: list[dict]) -> None:
    """Issue 10's noise claim over 50 iterations: no abort, the true error below 5 mm from iteration 10 on, and
    no creep (the max over 41-50 at most 1.25 x the max over 11-20)."""
    assert len(its) == 50 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e[9:]) < 5e-3, e
    assert max(e[40:50]) <= 1.25 * max(e[10:20]), e


def test_velocity_noise_keeps_control_and_the_rotors_free(velocity_noise_xy: list[dict]) -> None:
    """Before (session 3): the du_x, du_y channels differenced the noisy velocity into an acceleration and the
    rotors saturated 66-75 % of each iteration, xy at 1.3-4.4 m. With the model's acceleration once the
    velocity is noisy (quad_learner, tilt_rate_acceleration "auto") and the rate slew: measured 0.12 m, 9.4 mm,
    then 3.8-8.7 mm, the rotors never saturated; session 6, with the rate channels' position term: 64, 10.7,
    then 2.4-4.4 mm, never saturated."""
    its = velocity_noise_xy
    assert len(its) == 50 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert e[0] < 0.2, e
    assert max(e[2:]) < 0.015, e
    assert max(it["saturated_fraction"] for it in its) < 0.03, [it["saturated_fraction"] for it in its]


def test_noise_with_velocity_noise(velocity_noise_xy: list[dict]) -> None:
    """Below 5 mm from iteration 10 on, no creep, over 50 iterations (issue 10). Session 6: with a position term
    in the du_x, du_y errors while velocity noise is seen ([learner] velocity_noise_rate_position_gain_1_s = 3):
    64, 10.7, 4.4 mm, then 2.4-4.1 mm over iterations 10-20 (was 3.8-8.7 mm: the rate channels held the velocity,
    not the position, and the position walked off over an iteration; frozen tables gave the same, so not the
    learning). Over 50 iterations (then bench_robustness.py's range) 3 of 10-50 were above 5 mm, at most 7.15 mm;
    session 8 (model_residual_gain): 3, at most 6.30 mm (iteration 22). Session 13 (from iteration 2 Kp_x, Kp_y 6
    and the Q-filter at 4 Hz, velocity_noise_*): none of 10-50, at most 4.34 mm; 2.2-4.0 mm over 10-20; max of
    41-50 / max of 11-20 0.92."""
    _noise_claim(velocity_noise_xy)


def test_velocity_noise_take_off_50_iterations(tmp_path: Path) -> None:
    """The take-off with 1 cm/s of velocity noise on top of 5 mm, 0.2 deg. Before (session 7): the z feedback
    answered the noise with a spell of iteration 1 at the thrust limit, the capped_* rules for a vehicle short
    of thrust latched, and capped_keep_best took iteration 9 (6.95 mm) as worse than 8 (6.56 mm) and froze the
    table: 6.0-11 mm over iterations 10-50. With capped_noisy_worse_ratio (while noise is seen, worse means
    above 1.5 x the best) over 50 iterations (scripts/bench_robustness.py, load 1.4-3.4): 65, 61, 43, ... 8.2,
    then 4.0, 3.9, 3.4 mm at 10-12 and 2.3-4.7 mm over 10-50 but for iteration 22 (6.8 mm). Session 8
    (model_residual_gain, load 8-13): the same at 10-12, 2.5-6.3 mm over 13-50, 2 of 41 at or above 5 mm. Session 9
    (capped_noisy_free_learning_gain: its iterations 2+ never meet the thrust limit, so learned at 0.5 while falling):
    65, 61, 31, 15, 8.5, ..., 3.83, 2.36, 2.95 mm at 10-12 (start-offset rectification on); over 50 at most 6.52 mm.
    Session 13 (once velocity noise is seen x-y position gains x3 and the Q-filter at 4 Hz, velocity_noise_*): 2.6,
    2.6, 2.5 mm at 10-12; over 50 at most 4.89 mm (iteration 30; iteration 22 4.4 mm, was 6.52: the x-y loop's
    0.2-0.3 Hz answer to the velocity estimate's slow error, Kd / Kp of it, now a third)."""
    its, out = fly(tmp_path, [*EQ52, *NOISE, "--noise-vel-m-s", "0.01"], "takeoff", 50)
    _noise_claim(its)
    kept = re.search(r"iteration (\d+) \([^)]*\) is worse than iteration \d+ .*flying iteration", out)
    assert kept is None or int(kept.group(1)) > 12, out     # the learning goes on past iteration 12 (was: 9)
    assert out.count("x-y position gains x3 from iteration 2") == 1, out


@pytest.mark.parametrize("mission", ["landing", "circle", "xy_long"])
def test_velocity_noise_other_missions_50_iterations(tmp_path: Path, mission: str) -> None:
    """Issue 10's noise claim with 1 cm/s of velocity noise, over 50 iterations (wall: landing 7 s, xy_long 22 s,
    the circle 30 s; before session 13 over 12: the 50 were not met).
    The landing, measured (session 8, load 8-13): 52.7, 26.5, 9.4 mm, then 4.0, 2.2, 3.2 mm over iterations 10-12.
    The circle (session 9, capped_noisy_free_learning_gain 0.5; lockstep, so load-free): 1527, 228, 111, 55, 24,
    12.2, 6.8, 4.9, 4.6, then 4.41, 3.99, 4.09 mm over 10-12 (was a strict xfail: 10.6, 9.7, 8.5 mm; its noisy
    iteration 1 latched the capped_* rules, whose gain of 0.3 took 0.7 x per iteration). xy_long was a strict xfail
    (session 8: 4.39, 4.47, 5.24 mm over 10-12; 9 of 10-50 at or above 5 mm, at most 6.04 mm at iteration 22, the
    worst on every mission: the same noise draw). Session 13, once velocity noise is seen Kp_x, Kp_y x3 and the
    Q-filter at 4 Hz (velocity_noise_kp_xy_scale, velocity_noise_qfilter_hz), over 50 iterations: landing 2.7, 2.2,
    3.7 mm at 10-12, at most 4.61 mm over 10-50; xy_long 4.4, 3.2, 3.5 mm, at most 4.44; the circle 4.5, 3.7, 4.1
    mm, at most 4.47 (iteration 2 88 mm, was 228; with the x3 alone 10 of 10-50 at 5.1-6.6 mm: its table, learned
    at 10 Hz, took in each iteration's noise until worse twice, and was kept with 4.4 mm of z error repeating at
    the thrust peak)."""
    its, _ = fly(tmp_path, [*EQ52, *NOISE, "--noise-vel-m-s", "0.01"], mission, 50, timeout_s=600.0)
    _noise_claim(its)


def _random_claim(its: list[dict]) -> None:
    assert len(its) == 30 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e) <= 1.5 * e[0], e
    assert np.mean(e[9:30]) < e[0], e


@pytest.mark.parametrize("mission", ["takeoff", "landing"])
def test_random_disturbance_30_iterations(tmp_path: Path, mission: str) -> None:
    its, _ = fly(tmp_path, ["--clock", "lockstep", "--disturbance", "random"], mission, 30)
    _random_claim(its)


@pytest.mark.parametrize("mission", ["xy", "xy_long"])
def test_random_disturbance_30_iterations_translations(tmp_path: Path, mission: str) -> None:
    """The unexplained acceleration does not repeat (nu ~ 1, estimation/repeat.py): s(k) is capped at
    1 and the iteration gain at 0.5 from iteration 3 (nu needs two iterations), so the rotors no
    longer saturate chasing the last realization (before: xy 30-54 % of each iteration, 0.4-2.2 m)."""
    its, out = fly(tmp_path, ["--clock", "lockstep", "--disturbance", "random"], mission, 30)
    _random_claim(its)
    assert max(it["saturated_fraction"] for it in its[2:]) < 0.01
    assert out.count("the disturbance does not repeat") == 1


@pytest.fixture(scope="module")
def random_circle(tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """The circle under --disturbance random: one flight of 30 iterations (the issue's count) for both tests."""
    its, _ = fly(tmp_path_factory.mktemp("randcircle"), ["--clock", "lockstep", "--disturbance", "random"],
                 "circle", 30, timeout_s=600.0)
    return its


def test_random_disturbance_circle_keeps_control_in_its_first_iterations(random_circle: list[dict]) -> None:
    """Before (session 3) it lost control in iteration 1 on feedback alone: the disturbance's 20 Hz content
    reached the roll-rate commands through the differenced velocity, -3..+2 rad/s from one sample to the next,
    and the attitude law put a rotor at 0 and its opposite at 279 rad/s. With the rate slew (quad_learner
    max_tilt_rate_step_rad_s 0.5, s(k) <= 1 after an iteration it bounded) measured 0.214, 0.078, 0.064 m, the
    rotors saturated 1 % at most (in process, 3 seeds: 0.20-0.21, 0.08-0.10, 0.04-0.07 m)."""
    its = random_circle[:3]
    assert len(its) == 3 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e) <= 1.5 * e[0] and e[0] < 0.5, e
    assert max(it["saturated_fraction"] for it in its) < 0.03


def test_random_disturbance_circle(random_circle: list[dict]) -> None:
    """Before (sessions 4-6) lost in iterations 4-7: the stored du_x, du_y grew to their 3 rad/s bound, and
    once z's answers to the random d1 shrank the height-first tilt bound for a moment, its per-axis clamp
    pointed the acceleration off the path of a heading d4 had turned 20-29 deg. With the bound along
    (u_x, u_y)'s direction ([learner] tilt_keeps_direction) and the Q-filter at 3 Hz ([learner]
    nonrepeating_qfilter_hz), both once the disturbance is judged not to repeat, in process (session 7, seeds 0-2, 30
    iterations): at most 1.17, 1.00, 1.00 x iteration 1, mean of 10-30 0.72, 0.73, 0.70 x, max |du| 0.7-1.05 rad/s."""
    its = random_circle
    _random_claim(its)


def test_heavier_vehicle_take_off_is_reported_infeasible_and_does_not_grow(tmp_path: Path) -> None:
    """At full eq. 5.2 a 0.676 kg OS4 (14.4 m/s^2: g / the hover thrust it publishes) cannot climb 10 m in 5 s
    and keep 4 m/s^2 for the disturbance (16.1 needed): the ground station says so, once, and flies the
    take-off 2 x slower (missions/time_scaled.py). Measured (2026-12-23, load 2-4): 0.127, 0.118, 0.111, ...
    0.098 m at iteration 8, rotors 44-45 % saturated (eq. 5.2's d1 in the hover); as given it flew 0.27 m in
    every iteration, 42 % saturated. It must keep flying and not get worse after iteration 3."""
    its, out = fly(tmp_path, [*EQ52, *HEAVY], "takeoff", 8)
    assert len(its) == 8 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert all(e[k + 1] <= e[k] * 1.02 for k in range(2, 7)), e
    assert all(it["saturated_fraction"] > 0.2 for it in its)
    assert out.count("infeasible for this vehicle") == 1
    assert "mission infeasible for this vehicle: takeoff needs 16.1 m/s^2 of 14.4" in out
    assert "flying it 2 x slower" in out and "takeoff_x2 iter   8" in out


@pytest.fixture(scope="module")
def heavy_xy(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], str]:
    """xy on the heavier vehicle at full eq. 5.2: one flight of 8 iterations (2 x slower) for the tests below."""
    return fly(tmp_path_factory.mktemp("heavyxy"), [*EQ52, *HEAVY], "xy", 8)


def test_heavier_vehicle_xy_keeps_control_and_learns(heavy_xy: tuple[list[dict], str]) -> None:
    """Before (session 4): iteration 1 at 1.77 m (rotors saturated 64 %), iteration 2 aborted at the position
    bound. Sessions 5-7, as given with the rules for a vehicle short of thrust (LearnerConfig capped_*): 0.256,
    0.253, 0.287, then 0.253 m (iteration 2's table kept), 66-69 % saturated, the flights 10-50 % apart from one
    iteration to the next (no learning curve). Session 8: its 3.27 m/s^2 of horizontal acceleration does not fit
    the 0.87 the vehicle's 4 % of spare thrust leaves the tilt (missions/time_scaled.py horizontal_budget_m_s2), so
    it flies 2 x slower and learns as a nominal mission does: measured (2026-12-23, load 10) 0.0831, 0.0779,
    0.0717, 0.0672, 0.0625, 0.0608, 0.0599, 0.0596 m, rotors 45-46 % saturated (eq. 5.2 in the hover: the take-off
    x2 is at 44-45 %)."""
    its, out = heavy_xy
    assert len(its) == 8 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e) < 0.2, e
    assert all(e[k + 1] <= e[k] * 1.02 for k in range(7)), e
    assert e[-1] < 0.8 * e[0] and e[-1] == pytest.approx(min(e), rel=1e-2), e
    assert all(0.2 < it["saturated_fraction"] < 0.5 for it in its), [it["saturated_fraction"] for it in its]
    assert "xy_x2 iter   8" in out


def test_heavier_vehicle_xy_infeasibility_is_said_once(heavy_xy: tuple[list[dict], str]) -> None:
    """fly says once why it flies xy slower, and once that the slower version is still short of thrust (eq. 5.2's
    d1 in the hover saturates the rotors 45 % of iteration 1), and keeps flying."""
    its, out = heavy_xy
    assert its[0]["saturated_fraction"] > 0.2
    assert out.count("infeasible for this vehicle") == 1
    assert ("mission infeasible for this vehicle: xy needs 3.27 m/s^2 of horizontal acceleration, 0.87 left by 14.4"
            in out)
    assert "flying it 2 x slower" in out
    assert out.count("the slower version is still short of thrust") == 1
    assert "of iteration 1 on feedback alone" in out


def test_heavier_vehicle_xy_long_keeps_control_and_does_not_grow(tmp_path: Path) -> None:
    """Before (session 5): iteration 1 aborted at the position bound (1.76 m > 1.75 m at t = 4.66 s, rotors 85 %
    saturated): the per-axis tilt clamp pointed the acceleration off the path. Session 6, as given, with the bound
    on the length of (u_x, u_y) (tilt_keeps_direction): 0.433, 0.373, 0.408, then 0.373 m (iteration 2's table
    kept), 66-67 %. Session 8: 3.63 m/s^2 of horizontal acceleration against the 0.87 left: 2.25 x slower,
    measured (2026-12-23, load 13) 0.0813, 0.0754,
    0.0695, 0.0660, 0.0628 m (0.0579 at 10), rotors 45-46 % saturated."""
    its, out = fly(tmp_path, [*EQ52, *HEAVY], "xy_long", 5)
    assert len(its) == 5 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e) < 0.2, e
    assert all(e[k + 1] <= e[k] * 1.02 for k in range(4)), e
    assert e[-1] == pytest.approx(min(e), rel=1e-2), e
    assert out.count("infeasible for this vehicle") == 1
    assert "mission infeasible for this vehicle: xy_long needs 3.63 m/s^2 of horizontal acceleration" in out
    assert "flying it 2.25 x slower" in out and "xy_long_x2.25 iter   5" in out


@pytest.fixture(scope="module")
def heavy_circle(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], str]:
    """The circle on the heavier vehicle at full eq. 5.2: one flight of 7 iterations (at x3, 60 s each) for the
    tests below."""
    return fly(tmp_path_factory.mktemp("heavycircle"), [*EQ52, *HEAVY], "circle", 7)


def test_heavier_vehicle_circle_keeps_control(heavy_circle: tuple[list[dict], str]) -> None:
    """Before (session 6): iteration 1 aborted at the position bound (1.95 m at t = 8.15 s, rotors 69 %
    saturated). Session 7: the circle needs 15.5 of the vehicle's 14.4 m/s^2 (peak |a + (g + 4 m/s^2) e_z|), flown
    1.5 x slower: 0.412, 0.404, 0.392, 0.388, 0.349, 0.427, then 0.349 m (iteration 5's table kept), 62-65 %. Session
    8: at x1.5 its 3.08 m/s^2 of horizontal acceleration saturated the rotors 83 % in mid-circle against 45 % in the
    hover; the tilt budget (0.87 m/s^2, missions/time_scaled.py) takes it 3 x slower (6.94 / 9 = 0.77), where the
    path adds no saturation to the hover's: measured (2026-12-23, load 9-13) 0.0826, 0.0791, 0.0727, 0.0660,
    0.0619, 0.0619, 0.0616 m (0.0578 at 9), 44-45 %."""
    its, out = heavy_circle
    assert len(its) == 7 and not any(it["aborted"] for it in its)
    e = true_errors(its)
    assert max(e) < 0.2, e
    assert e[-1] == pytest.approx(min(e), rel=1e-2), e           # the best version found, flown last
    assert out.count("infeasible for this vehicle") == 1
    assert "mission infeasible for this vehicle: circle needs 15.5 m/s^2 of 14.4" in out
    assert "flying it 3 x slower" in out and "circle_x3 iter   7" in out


def test_heavier_vehicle_circle_error_non_increasing_after_iteration_3(
        heavy_circle: tuple[list[dict], str]) -> None:
    """Issue 10's "error non-increasing after iteration 3" (within 2 %), which session 7's x1.5 missed (iteration
    6 22 % worse than 5). Forced factors, over MAVLink (2026-12-23, load 9-11, 10 iterations): x2.5 0.142, 0.173,
    0.202, then 0.173 m (47 %), x3 0.0826 ... 0.0578, 0.0580 m (44-45 %)."""
    e = true_errors(heavy_circle[0])
    assert all(e[k + 1] <= e[k] * 1.02 for k in range(2, len(e) - 1)), e


@pytest.mark.parametrize("plant", [["--param", "MDL_MASS_KG=0.598"],
                                   ["--disturbance-level", "0.5", *HEAVY]], ids=["mass+15%", "heavy-half-eq52"])
def test_heavier_vehicle_where_feasible_below_1_mm_by_iteration_5(tmp_path: Path, plant: list[str]) -> None:
    its, _ = fly(tmp_path, [*EQ52, *plant], "xy", 5)
    assert not any(it["aborted"] for it in its)
    assert true_errors(its)[4] < 1e-3


def test_heading_learned_from_the_ground_station(tmp_path: Path) -> None:
    """With [learner] heading_gain = 6 (lead 1 s) the take-off's heading error falls from 6.86 deg
    iteration after iteration, below 0.5 deg by iteration 5, and the position still learns below
    1 mm by iteration 5."""
    its, _ = fly(tmp_path, EQ52, "takeoff", 6, config="[learner]\nheading_gain = 6.0\n")
    psi = [it["psi_deg"] for it in its]
    assert psi[0] > 6.0 and all(psi[k + 1] < psi[k] for k in range(5)) and psi[4] < 0.5, psi
    assert true_errors(its)[4] < 1e-3


def test_clean_true_error_equals_measured(tmp_path: Path) -> None:
    """Without noise the ground truth and the telemetry agree (float32 on the wire), so the true
    column can be trusted where it differs."""
    its, out = fly(tmp_path, EQ52, "xy", 3)
    assert "the disturbance does not repeat" not in out          # eq. 5.2 repeats: nu ~ 0
    for it in its:
        measured = max(it["e_x_m"], it["e_y_m"], it["e_z_m"])
        assert it["true_max_position_error_m"] == pytest.approx(measured, rel=1e-3, abs=1e-6)
        assert it["saturated_fraction"] == 0.0
