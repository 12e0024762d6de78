"""Missions: eq. 4.86 boundary conditions, analytic derivatives, thesis parameters, file loaders."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_gcs.missions import (
    MISSION_NAMES,
    PolynomialSegment,
    SegmentPath,
    Trajectory,
    TrajectoryFileError,
    UnknownMissionError,
    get_mission,
    load_csv_trajectory,
    load_mission_toml,
    load_trajectory,
    sample_on_grid,
    time_grid,
    unit_quintic,
)

EXAMPLE_SQUARE = Path(__file__).resolve().parents[1] / "examples" / "missions" / "square.toml"


# --- eq. 4.86 -----------------------------------------------------------------

@pytest.mark.parametrize("duration_s", [1.0, 5.0, 15.0])
def test_quintic_boundary_conditions(duration_s: float) -> None:
    f, df, ddf = unit_quintic(np.array([0.0, duration_s]), duration_s)
    assert f.tolist() == [0.0, 1.0]
    np.testing.assert_allclose(df, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddf, 0.0, atol=1e-12)
    # Midpoint: f(T/2) = 1/2 and peak speed 15/(8T) (the polynomial's known maximum).
    f_mid, df_mid, ddf_mid = unit_quintic(np.array([duration_s / 2]), duration_s)
    assert f_mid[0] == pytest.approx(0.5)
    assert df_mid[0] == pytest.approx(15.0 / (8.0 * duration_s))
    assert ddf_mid[0] == pytest.approx(0.0, abs=1e-12)


def test_quintic_derivatives_match_finite_differences() -> None:
    t = np.linspace(0.0, 5.0, 5001)
    f, df, ddf = unit_quintic(t, 5.0)
    inner = slice(1, -1)  # np.gradient is one-sided (1st order) at the ends
    np.testing.assert_allclose(np.gradient(f, t)[inner], df[inner], atol=1e-6)
    np.testing.assert_allclose(np.gradient(df, t)[inner], ddf[inner], atol=1e-6)


def test_quintic_holds_outside_interval() -> None:
    f, df, ddf = unit_quintic(np.array([-3.0, 7.0]), 5.0)
    assert f.tolist() == [0.0, 1.0]
    assert df.tolist() == [0.0, 0.0] and ddf.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="duration_s"):
        unit_quintic(np.array([0.0]), 0.0)


# --- every mission --------------------------------------------------------------

@pytest.mark.parametrize("name", MISSION_NAMES)
def test_analytic_derivatives_match_numerical(name: str) -> None:
    m = get_mission(name)
    t = np.linspace(0.0, m.duration_s, 20001)
    s = m.sample(t)
    scale_v = max(1.0, float(np.abs(s.vel_m_s).max()))
    scale_a = max(1.0, float(np.abs(s.acc_m_s2).max()))
    # np.gradient is 2nd-order accurate inside; compare away from the one-sided ends.
    inner = slice(2, -2)
    np.testing.assert_allclose(np.gradient(s.pos_m, t, axis=0)[inner], s.vel_m_s[inner], atol=1e-4 * scale_v)
    np.testing.assert_allclose(np.gradient(s.vel_m_s, t, axis=0)[inner], s.acc_m_s2[inner], atol=1e-4 * scale_a)


@pytest.mark.parametrize("name", MISSION_NAMES)
def test_mission_starts_and_ends_at_rest_and_holds(name: str) -> None:
    m = get_mission(name)
    assert isinstance(m, Trajectory)
    assert m.name == name
    T = m.duration_s
    s = m.sample(np.array([-1.0, 0.0, T, T + 3.0]))
    np.testing.assert_allclose(s.pos_m[1], m.initial_pos_m, atol=1e-12)
    np.testing.assert_allclose(s.pos_m[0], s.pos_m[1], atol=1e-12)
    np.testing.assert_allclose(s.pos_m[3], s.pos_m[2], atol=1e-12)
    np.testing.assert_allclose(s.vel_m_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.acc_m_s2, 0.0, atol=1e-9)
    assert s.yaw_rad.tolist() == [0.0] * 4


def test_takeoff_and_landing() -> None:
    up, down = get_mission("takeoff"), get_mission("landing")
    assert up.duration_s == 5.0 and down.duration_s == 5.0
    np.testing.assert_allclose(up.initial_pos_m, [0, 0, 0])
    np.testing.assert_allclose(up.sample(np.array([5.0])).pos_m[0], [0, 0, 10.0])
    np.testing.assert_allclose(down.initial_pos_m, [0, 0, 10.0])
    np.testing.assert_allclose(down.sample(np.array([5.0])).pos_m[0], [0, 0, 0])
    # Eq. 5.4 is the mirror of 5.3: Z_land(t) = 10 - Z_takeoff(t).
    t = time_grid(5.0, 0.01)
    assert t.shape == (501,)
    np.testing.assert_allclose(down.sample(t).pos_m[:, 2], 10.0 - up.sample(t).pos_m[:, 2], atol=1e-12)


@pytest.mark.parametrize(("name", "S", "T"), [("xy", 10.0, 5.0), ("xy_long", 100.0, 15.0)])
def test_xy_translation(name: str, S: float, T: float) -> None:
    m = get_mission(name)
    assert m.duration_s == T
    s = sample_on_grid(m, 0.01)
    np.testing.assert_allclose(s.pos_m[-1], [S, S, 0.0])
    np.testing.assert_allclose(s.pos_m[:, 0], s.pos_m[:, 1])  # eq. 5.5: X_d = Y_d
    assert np.all(s.pos_m[:, 2] == 0.0)
    assert float(np.abs(s.vel_m_s[:, 0]).max()) == pytest.approx(15 * S / (8 * T), rel=1e-4)


def test_horizontal_circle_radius_and_direction() -> None:
    m = get_mission("circle")
    assert m.duration_s == 20.0
    s = sample_on_grid(m, 0.01)
    r = np.linalg.norm(s.pos_m[:, :2] - np.array([20.0, 0.0]), axis=1)
    np.testing.assert_allclose(r, 20.0, atol=1e-9)
    assert np.all(s.pos_m[:, 2] == 0.0)
    # Sec. 5.5: starts at the origin and moves in +X and -Y; spans X in [0, 40], Y in [-20, 20].
    early = m.sample(np.array([1.0])).pos_m[0]
    assert early[0] > 0 and early[1] < 0
    assert s.pos_m[:, 0].min() == pytest.approx(0.0, abs=1e-9)
    assert s.pos_m[:, 0].max() == pytest.approx(40.0, abs=1e-3)
    assert s.pos_m[:, 1].min() == pytest.approx(-20.0, abs=1e-3)
    assert s.pos_m[:, 1].max() == pytest.approx(20.0, abs=1e-3)
    # Centripetal acceleration at peak speed (mid-mission, f'' = 0) is v^2 / R toward the centre.
    mid = m.sample(np.array([10.0]))
    v = np.linalg.norm(mid.vel_m_s[0])
    a = mid.acc_m_s2[0]
    to_centre = np.array([20.0, 0.0, 0.0]) - mid.pos_m[0]
    np.testing.assert_allclose(a, v**2 / 20.0 * to_centre / np.linalg.norm(to_centre), atol=1e-9)


def test_spatial_circle_altitude() -> None:
    m = get_mission("spatial_circle")
    R = 20.0
    assert m.duration_s == 20.0
    assert m.initial_pos_m[2] == pytest.approx(1.25 * R)
    s = sample_on_grid(m, 0.01)
    np.testing.assert_allclose(np.linalg.norm(s.pos_m[:, :2] - [R, 0.0], axis=1), R, atol=1e-9)
    # Eq. 5.7: Z = R/2 cos(2 pi f) + 0.75 R, lowest (0.25 R) half-way round, at t = T/2.
    assert s.pos_m[:, 2].min() == pytest.approx(0.25 * R, abs=1e-9)
    assert s.pos_m[1000, 2] == pytest.approx(0.25 * R, abs=1e-9)
    np.testing.assert_allclose(s.pos_m[-1], [0.0, 0.0, 1.25 * R], atol=1e-9)


def test_unknown_mission_lists_known_names() -> None:
    with pytest.raises(UnknownMissionError) as info:
        get_mission("loop_the_loop")
    assert isinstance(info.value, ValueError)
    msg = str(info.value)
    assert "loop_the_loop" in msg
    for name in MISSION_NAMES:
        assert name in msg


def test_segment_path_rejects_discontinuity() -> None:
    a = PolynomialSegment(np.zeros(3), np.array([1.0, 0, 0]), 2.0)
    b = PolynomialSegment(np.array([2.0, 0, 0]), np.array([3.0, 0, 0]), 2.0)
    with pytest.raises(ValueError, match="segment 2 starts at"):
        SegmentPath("gap", (a, b))
    with pytest.raises(ValueError, match="duration_s"):
        PolynomialSegment(np.zeros(3), np.ones(3), -1.0)


# --- CSV files -------------------------------------------------------------------

def _write_csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def test_csv_round_trip_position_only(tmp_path: Path) -> None:
    ref = get_mission("circle")
    t = np.linspace(0.0, ref.duration_s, 401)
    s = ref.sample(t)
    rows = [f"{ti:.17g},{p[0]:.17g},{p[1]:.17g},{p[2]:.17g}" for ti, p in zip(t, s.pos_m, strict=True)]
    traj = load_trajectory(_write_csv(tmp_path / "c.csv", "t_s,x_m,y_m,z_m", rows))
    assert traj.name == "c" and traj.duration_s == pytest.approx(20.0)
    tq = np.linspace(0.0, 20.0, 1237)  # between the knots
    got, want = traj.sample(tq), ref.sample(tq)
    np.testing.assert_allclose(got.pos_m, want.pos_m, atol=2e-3)
    np.testing.assert_allclose(got.vel_m_s, want.vel_m_s, atol=0.05)  # spline derivative
    np.testing.assert_allclose(traj.sample(t).pos_m, s.pos_m, atol=1e-9)  # through the samples
    after = traj.sample(np.array([25.0]))
    np.testing.assert_allclose(after.pos_m[0], s.pos_m[-1], atol=1e-9)
    assert after.vel_m_s.tolist() == [[0.0, 0.0, 0.0]]


def test_csv_with_derivatives_is_exact_at_samples(tmp_path: Path) -> None:
    ref = get_mission("takeoff")
    t = np.linspace(0.0, 5.0, 11)
    s = ref.sample(t)
    header = "t_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,ax_m_s2,ay_m_s2,az_m_s2,yaw_rad"
    rows = [
        ",".join(repr(float(v)) for v in [t[i], *s.pos_m[i], *s.vel_m_s[i], *s.acc_m_s2[i], 0.1 * t[i]])
        for i in range(t.size)
    ]
    traj = load_csv_trajectory(_write_csv(tmp_path / "d.csv", header, rows))
    got = traj.sample(t)
    np.testing.assert_allclose(got.vel_m_s, s.vel_m_s, atol=1e-9)
    np.testing.assert_allclose(got.acc_m_s2, s.acc_m_s2, atol=1e-9)
    # Quintic Hermite through a quintic reproduces it everywhere.
    tq = np.linspace(0, 5, 333)
    np.testing.assert_allclose(traj.sample(tq).pos_m, ref.sample(tq).pos_m, atol=1e-9)
    np.testing.assert_allclose(traj.sample(np.array([2.5])).yaw_rad, [0.25])


@pytest.mark.parametrize(
    ("header", "rows", "problem", "line"),
    [
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "1,0,0,1", "1,0,0,2"], "not strictly increasing", 4),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "2,0,0,1", "1,0,0,2"], "not strictly increasing", 4),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "1,nan,0,1"], "NaN or inf", 3),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "1,0,inf,1"], "NaN or inf", 3),
        ("t_s,x_m,y_m", ["0,0,0", "1,0,0"], "missing required column(s) ['z_m']", 1),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0"], "at least 2 data rows", None),
        ("t_s,x_m,y_m,z_m,vx_m_s", ["0,0,0,0,0", "1,0,0,1,0"], "need ['vy_m_s', 'vz_m_s']", None),
        ("t_s,x_m,y_m,z_m,speed", ["0,0,0,0,0", "1,0,0,1,0"], "unknown column(s) ['speed']", 1),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "1,0,0"], "expected 4 values, got 3", 3),
        ("t_s,x_m,y_m,z_m", ["0,0,0,0", "1,0,zero,1"], "'zero' is not a number", 3),
        ("t_s,x_m,y_m,z_m", ["0.5,0,0,0", "1,0,0,1"], "start at t_s = 0", 2),
    ],
)
def test_csv_bad_input(tmp_path: Path, header: str, rows: list[str], problem: str, line: int | None) -> None:
    path = _write_csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(TrajectoryFileError) as info:
        load_trajectory(path)
    msg = str(info.value)
    assert problem in msg
    assert str(path) in msg
    if line is not None:
        assert f"{path}:{line}:" in msg


# --- TOML files ------------------------------------------------------------------

def test_example_square_mission() -> None:
    sq = load_mission_toml(EXAMPLE_SQUARE)
    assert sq.name == "square"
    assert sq.duration_s == pytest.approx(28.0)
    corners = sq.sample(np.array([0.0, 4.0, 9.0, 14.0, 19.0, 24.0, 28.0])).pos_m
    np.testing.assert_allclose(
        corners, [[0, 0, 0], [0, 0, 5], [10, 0, 5], [10, 10, 5], [0, 10, 5], [0, 0, 5], [0, 0, 0]], atol=1e-12
    )
    t = np.linspace(0, 28, 28001)
    s = sq.sample(t)
    np.testing.assert_allclose(np.gradient(s.pos_m, t, axis=0)[2:-2], s.vel_m_s[2:-2], atol=1e-4)
    # Rest at every corner: the velocity is continuous across segment joins.
    np.testing.assert_allclose(sq.sample(np.array([4.0, 9.0, 14.0])).vel_m_s, 0.0, atol=1e-12)


def test_toml_builtin_mission(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text('mission = "xy_long"\n')
    m = load_trajectory(p)
    assert m.name == "xy_long" and m.duration_s == 15.0
    p.write_text('mission = "barrel_roll"\n')
    with pytest.raises(TrajectoryFileError, match="unknown mission 'barrel_roll'.*takeoff"):
        load_mission_toml(p)


def test_toml_segments_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "two.toml"
    p.write_text(
        'yaw_rad = 0.5\n[[segment]]\nduration_s = 2.0\nfrom = [0, 0, 1]\nto = [3, 0, 1]\n'
        "[[segment]]\nduration_s = 3\nfrom = [3, 0, 1]\nto = [3, -4, 2.5]\n"
    )
    m = load_trajectory(p)
    assert m.name == "two" and m.duration_s == 5.0
    np.testing.assert_allclose(m.initial_pos_m, [0, 0, 1])
    s = m.sample(np.array([1.0, 2.0, 3.5, 5.0]))
    np.testing.assert_allclose(s.pos_m, [[1.5, 0, 1], [3, 0, 1], [3, -2, 1.75], [3, -4, 2.5]], atol=1e-12)
    assert s.yaw_rad.tolist() == [0.5] * 4


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("[[segment]]\nduration_s = -2.0\nfrom = [0,0,0]\nto = [1,0,0]\n", "duration_s must be > 0"),
        ("[[segment]]\nduration_s = 2.0\nfrom = [0,0,0]\nto = [1,0,0]\nspeed = 3\n", "unknown key(s) ['speed']"),
        ("altitude = 3\n[[segment]]\nduration_s = 2.0\nfrom = [0,0,0]\nto = [1,0,0]\n", "unknown key(s) ['altitude']"),
        ("[[segment]]\nduration_s = 2.0\nto = [1,0,0]\n", "segment 1: missing 'from'"),
        ("[[segment]]\nduration_s = 2.0\nfrom = [0,0]\nto = [1,0,0]\n", "must be a list of 3 numbers"),
        ("[[segment]]\nduration_s = nan\nfrom = [0,0,0]\nto = [1,0,0]\n", "finite number"),
        ("[[segment]]\nduration_s = 1\nfrom = [0,0,0]\nto = [1,0,0]\n"
         "[[segment]]\nduration_s = 1\nfrom = [5,0,0]\nto = [6,0,0]\n",
         "segment 2: 'from' [5.0, 0.0, 0.0] differs from the previous 'to'"),
        ('mission = "takeoff"\n[[segment]]\nduration_s = 1\nfrom = [0,0,0]\nto = [1,0,0]\n', "exactly one of"),
        ("", "exactly one of"),
        ("[[segment]\n", "invalid TOML"),
    ],
)
def test_toml_bad_input(tmp_path: Path, text: str, problem: str) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(TrajectoryFileError) as info:
        load_trajectory(p)
    assert problem in str(info.value)
    assert str(p) in str(info.value)


def test_toml_error_names_the_segment_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("# ok\n[[segment]]\nduration_s = 1\nfrom = [0,0,0]\nto = [1,0,0]\n\n"
                 "[[segment]]\nduration_s = -1\nto = [2,0,0]\n")
    with pytest.raises(TrajectoryFileError, match=rf"{p}:7: segment 2: duration_s must be > 0"):
        load_trajectory(p)


def test_unsupported_suffix(tmp_path: Path) -> None:
    p = tmp_path / "path.json"
    p.write_text("{}")
    with pytest.raises(TrajectoryFileError, match="unsupported trajectory file suffix '.json'"):
        load_trajectory(p)
    with pytest.raises(TrajectoryFileError, match="cannot read file"):
        load_trajectory(tmp_path / "missing.csv")
