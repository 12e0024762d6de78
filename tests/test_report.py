"""Reports: Table 5-1 formatting, comparison ratios, and PNG figures inspected as figure objects."""
from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from ilc_gcs.missions import get_mission, sample_on_grid
from ilc_gcs.report import plots
from ilc_gcs.report.table import (
    FIELDS,
    ReferenceRow,
    format_comparison,
    format_markdown,
    format_table,
    ratios,
)
from ilc_gcs.report.trace import IterationTrace
from protocol.summary import IterationSummary

RNG_SEED = 20110517


def _summaries(n: int, rate: float, seed: int) -> list[IterationSummary]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(1, n + 1):
        v = rng.uniform(0.5, 2.0, 6) * np.array([0.5, 0.5, 0.02, 1.2, 1.2, 6.8]) * rate ** (k - 1)
        out.append(IterationSummary(k, *map(float, v), sim_time_s=5.0, wall_time_s=0.01 * k))
    return out


def _traces(ks: tuple[int, ...], with_rotors: bool = True) -> list[IterationTrace]:
    s = sample_on_grid(get_mission("spatial_circle"), 0.05)
    rng = np.random.default_rng(RNG_SEED)
    traces = []
    for k in ks:
        pos = s.pos_m + rng.normal(0.0, 0.3 / k, s.pos_m.shape)
        ang = rng.normal(0.0, 0.05 / k, (s.t_s.size, 3))
        omega = 201.9 + rng.uniform(-40, 40, (s.t_s.size, 4)) if with_rotors else None
        traces.append(IterationTrace(k, s.t_s, pos, s.pos_m, ang, omega))
    return traces


# --- tables ------------------------------------------------------------------------

def test_text_table_contains_every_number_in_thesis_format() -> None:
    rows = _summaries(9, 0.5, RNG_SEED)
    text = format_table(rows, title="take-off, PD online")
    lines = text.splitlines()
    assert lines[0] == "take-off, PD online"
    for title in ("k", "|e_x| (m)", "|e_y| (m)", "|e_z| (m)", "|phi| (deg)", "|theta| (deg)", "|psi| (deg)"):
        assert title in lines[1]
    body = lines[3:]
    assert len(body) == 9
    for s, line in zip(rows, body, strict=True):
        cells = line.split()
        assert cells[0] == str(s.k)
        assert cells[1:] == [f"{getattr(s, f):.4e}" for f in FIELDS]
        assert all(re.fullmatch(r"\d\.\d{4}e[+-]\d\d", c) for c in cells[1:])


def test_aborted_rows_are_marked_with_reason() -> None:
    rows = _summaries(3, 0.5, 1)
    rows[2] = IterationSummary(3, float("nan"), 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 0.1, aborted=True, note="diverged")
    text = format_table(rows)
    assert "3*" in text and "nan" in text
    assert "k = 3 aborted: diverged" in text


def test_markdown_table_has_consistent_columns() -> None:
    rows = _summaries(4, 0.3, 2)
    md = format_markdown(rows, title="landing")
    table = [line for line in md.splitlines() if line.startswith("|")]
    assert len(table) == 2 + 4
    for line in table:
        # Unescaped pipes delimit cells: 7 columns -> 8 delimiters.
        assert len(re.findall(r"(?<!\\)\|", line)) == 8
    assert r"\|e_x\| (m)" in table[0]
    for s, line in zip(rows, table[2:], strict=True):
        for f in FIELDS:
            assert f"{getattr(s, f):.4e}" in line


def test_comparison_table_and_ratios() -> None:
    ours = _summaries(9, 0.5, 3)
    thesis = [
        ReferenceRow.from_values(1, [5.4230e-1, 5.4233e-1, 2.2288e-2, 1.2445e0, 1.2443e0, 6.8584e0]),
        ReferenceRow.from_values(3, [5.8570e-2, 5.8567e-2, 1.1571e-5, 4.6324e-1, 4.6363e-1, 4.7586e0]),
        ReferenceRow.from_values(20, [1, 1, 1, 1, 1, 1]),  # no such iteration in ours: skipped
    ]
    text = format_comparison(ours, thesis, title="Table 5-1, gain set 1")
    body = text.splitlines()[3:]
    assert len(body) == 6  # (ours, thesis, ratio) for k = 1 and 3
    assert body[0].split()[:2] == ["1", "ours"] and body[3].split()[:2] == ["3", "ours"]
    assert body[1].split()[0] == "thesis" and "5.4230e-01" in body[1]
    r = ratios(ours, thesis)
    assert sorted(r) == [1, 3]
    want = ours[2].e_z_m / 1.1571e-5
    assert r[3]["e_z_m"] == pytest.approx(want)
    assert body[5].split()[1:][2] == f"{want:.3f}"
    md = format_comparison(ours, {1: thesis[0]}, markdown=True)
    assert md.count("| ratio |") == 1 and "5.4230e-01" in md
    with pytest.raises(ValueError, match="needs 6 values"):
        ReferenceRow.from_values(1, [1.0, 2.0])


# --- traces ------------------------------------------------------------------------

def test_trace_validates_shapes_and_gives_error() -> None:
    t = np.linspace(0, 1, 11)
    pos = np.zeros((11, 3))
    pos_d = np.ones((11, 3))
    tr = IterationTrace(2, t, pos, pos_d, np.zeros((11, 3)))
    np.testing.assert_array_equal(tr.error_m, np.ones((11, 3)))
    assert tr.rotor_omega_rad_s is None and tr.display_label == "k = 2"
    with pytest.raises(ValueError, match=r"pos_d_m must have shape \(11, 3\)"):
        IterationTrace(1, t, pos, np.ones((10, 3)), np.zeros((11, 3)))
    with pytest.raises(ValueError, match=r"rotor_omega_rad_s must have shape \(11, 4\)"):
        IterationTrace(1, t, pos, pos_d, np.zeros((11, 3)), np.zeros((11, 3)))


# --- plots -------------------------------------------------------------------------

def _assert_png(path: Path, fig_size_in: tuple[float, float]) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert (w, h) == (round(fig_size_in[0] * plots.DPI), round(fig_size_in[1] * plots.DPI))
    # Not a blank canvas: a real plot has many distinct colours.
    rgb = np.round(img[..., :3] * 255).astype(np.uint32)
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert np.unique(packed).size > 50
    assert 0.02 < float(np.mean(packed != 0xFFFFFF)) < 0.6  # ink on a mostly white page


def test_convergence_figure_and_png(tmp_path: Path) -> None:
    pd, spd = _summaries(9, 0.5, 4), _summaries(9, 0.1, 5)
    fig = plots.convergence_figure({"PD online": pd, "SPD": spd}, title="take-off")
    axes = fig.get_axes()
    assert len(axes) == 5
    top = axes[0]
    assert all(ax.get_yscale() == "log" for ax in axes)
    assert [line.get_label() for line in top.get_lines()][:2] == ["PD online", "SPD"]
    np.testing.assert_allclose(top.get_lines()[0].get_ydata(), [s.max_position_error_m for s in pd])
    np.testing.assert_allclose(top.get_lines()[1].get_xdata(), range(1, 10))
    # Bottom panels: e_x, e_y, e_z, psi per series.
    for ax, field in zip(axes[1:], ("e_x_m", "e_y_m", "e_z_m", "psi_deg"), strict=True):
        np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [getattr(s, field) for s in spd])
        assert ax.get_xlabel() == "iteration k"
    path = plots.plot_convergence({"PD online": pd, "SPD": spd}, tmp_path / "out" / "conv.png")
    assert path == tmp_path / "out" / "conv.png"
    _assert_png(path, tuple(fig.get_size_inches()))


def test_convergence_png_with_an_axis_that_is_exactly_zero(tmp_path: Path) -> None:
    """The take-off on a clean plant: e_x, e_y and psi are 0 in every iteration. A log axis with nothing
    on it cannot be drawn (it raised at savefig and ilc-gcs fly --plots lost its --json); that panel is
    linear and says so."""
    rows = [replace(s, e_x_m=0.0, e_y_m=0.0, psi_deg=0.0) for s in _summaries(3, 0.1, 6)]
    fig = plots.convergence_figure({"SPD": rows}, title="take-off")
    scales = [ax.get_yscale() for ax in fig.get_axes()]
    assert scales == ["log", "linear", "linear", "log", "linear"]
    assert "0 in every iteration" in [t.get_text() for t in fig.get_axes()[1].texts]
    path = plots.plot_convergence({"SPD": rows}, tmp_path / "conv.png")
    _assert_png(path, tuple(fig.get_size_inches()))


def test_tracking_figure_and_png(tmp_path: Path) -> None:
    traces = _traces((1, 3, 6, 9))
    fig = plots.tracking_figure(traces)
    axes = fig.get_axes()
    assert len(axes) == 7
    assert [ax.get_ylabel() for ax in axes] == ["X (m)", "Y (m)", "Z (m)", r"$\psi$ (deg)",
                                                "$e_x$ (mm)", "$e_y$ (mm)", "$e_z$ (mm)"]
    for i, ax in enumerate(axes[:4]):
        lines = ax.get_lines()
        assert len(lines) == 5  # four iterations + desired
        assert [ln.get_label() for ln in lines] == ["k = 1", "k = 3", "k = 6", "k = 9", "desired"]
        if i < 3:
            np.testing.assert_allclose(lines[-1].get_ydata(), traces[0].pos_d_m[:, i])
            np.testing.assert_allclose(lines[2].get_ydata(), traces[2].pos_m[:, i])
    np.testing.assert_allclose(axes[3].get_lines()[0].get_ydata(), np.degrees(traces[0].angles_rad[:, 2]))
    for i, ax in enumerate(axes[4:]):   # the error row: e = xd - x of each iteration, in mm, and the zero line
        lines = ax.get_lines()
        assert [ln.get_label() for ln in lines[:4]] == ["k = 1", "k = 3", "k = 6", "k = 9"]
        for trace, line in zip(traces, lines[:4], strict=True):
            np.testing.assert_allclose(line.get_ydata(), 1e3 * (trace.pos_d_m[:, i] - trace.pos_m[:, i]))
        assert list(lines[4].get_ydata()) == [0.0, 0.0]
    assert len(fig.legends) == 1
    path = plots.plot_tracking(traces, tmp_path / "track.png")
    _assert_png(path, tuple(fig.get_size_inches()))


def test_rotor_figure_and_png(tmp_path: Path) -> None:
    trace = _traces((10,))[0]
    fig = plots.rotors_figure(trace, omega_max_rad_s=279.0, hover_omega_rad_s=201.9)
    axes = fig.get_axes()
    assert len(axes) == 4
    for i, ax in enumerate(axes):
        lines = ax.get_lines()
        np.testing.assert_allclose(lines[0].get_ydata(), trace.rotor_omega_rad_s[:, i])
        assert np.all(np.asarray(lines[1].get_ydata()) == 279.0)  # the limit line
        assert ax.get_ylim()[1] > 279.0 and ax.get_ylim()[0] == 0.0
    path = plots.plot_rotors(trace, tmp_path / "rotors.png")
    _assert_png(path, tuple(fig.get_size_inches()))
    with pytest.raises(ValueError, match="no rotor speeds"):
        plots.plot_rotors(_traces((2,), with_rotors=False)[0], tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()


def test_plots_reject_empty_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one series"):
        plots.plot_convergence({}, tmp_path / "c.png")
    with pytest.raises(ValueError, match="at least one trace"):
        plots.plot_tracking([], tmp_path / "t.png")
