"""PNG figures of a learning run (Agg, no pyplot state): Figs. 5-5, 5-6 and 5-8 of the thesis.

Each ``*_figure`` function builds and returns a matplotlib Figure (for tests and
notebooks); each ``plot_*`` function saves it as a PNG and returns the path.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

from ilc_gcs.report.trace import IterationTrace
from protocol.summary import IterationSummary

DPI = 130
SERIES_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf")
CONVERGED_M = 0.01  # "approximately zero error": the 1 cm criterion used for Fig. 5-5's claims


def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, format="png", dpi=DPI)
    return p


def _positive(values: Sequence[float]) -> np.ndarray:
    """Values for a log axis: non-finite or non-positive become gaps."""
    arr = np.asarray(values, dtype=float)
    return np.where(np.isfinite(arr) & (arr > 0), arr, np.nan)


def _style(ax: Axes, title: str, ylabel: str, xlabel: str | None = None, log: bool = False) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)


def _tidy_log_axis(ax: Axes) -> None:
    """On a log axis spanning under ~1.5 decades, label 1-2-5 ticks plainly instead of 'n x 10^m'."""
    lo, hi = ax.get_ylim()
    if lo > 0 and hi / lo < 30:
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())


def convergence_figure(series: Mapping[str, Sequence[IterationSummary]], title: str = "") -> Figure:
    """Max position error per iteration (top) and per-axis maxima (bottom), log scale (Fig. 5-5)."""
    if not series:
        raise ValueError("convergence_figure needs at least one series")
    fig = _new_figure(12.0, 7.5)
    grid = fig.add_gridspec(2, 4, height_ratios=[1.25, 1.0])
    top = fig.add_subplot(grid[0, :])
    panels = [fig.add_subplot(grid[1, i], sharex=top) for i in range(4)]
    per_axis = (("e_x_m", r"max $|e_x|$", "error (m)"), ("e_y_m", r"max $|e_y|$", "error (m)"),
                ("e_z_m", r"max $|e_z|$", "error (m)"), ("psi_deg", r"max $|\psi|$", "angle (deg)"))
    for i, (label, rows) in enumerate(series.items()):
        colour = SERIES_COLOURS[i % len(SERIES_COLOURS)]
        k = [s.k for s in rows]
        top.plot(k, _positive([s.max_position_error_m for s in rows]), "-o", color=colour, lw=2.2, ms=5, label=label)
        bad = [s for s in rows if s.aborted]
        if bad:
            top.plot([s.k for s in bad], _positive([s.max_position_error_m for s in bad]), "x", color="k", ms=9,
                     mew=2, label=f"{label}: aborted")
        for ax, (field, _, _) in zip(panels, per_axis, strict=True):
            ax.plot(k, _positive([getattr(s, field) for s in rows]), "-o", color=colour, lw=1.2, ms=3, label=label)
    top.axhline(CONVERGED_M, color="0.35", ls="--", lw=1.0, label="1 cm")
    _style(top, r"Max position error, max($|e_x|$, $|e_y|$, $|e_z|$), per iteration", "error (m)", log=True)
    top.legend(loc="upper right", framealpha=0.9)
    for ax, (field, name, ylabel) in zip(panels, per_axis, strict=True):
        shown = any(np.any(_positive([getattr(s, field) for s in rows]) > 0) for rows in series.values())
        _style(ax, name, ylabel, xlabel="iteration k", log=shown)
        if shown:
            _tidy_log_axis(ax)
        else:               # a log axis with nothing on it cannot be drawn (the take-off's x, y: exactly 0)
            ax.set_ylim(-1.0, 1.0)
            ax.text(0.5, 0.5, "0 in every iteration", transform=ax.transAxes, ha="center", va="center",
                    color="0.35")
    _tidy_log_axis(top)
    top.xaxis.set_major_locator(MaxNLocator(integer=True))
    top.tick_params(labelbottom=True)
    top.set_xlabel("iteration k")
    fig.suptitle(title or "Convergence over iterations", fontsize=13, fontweight="bold")
    return fig


def plot_convergence(series: Mapping[str, Sequence[IterationSummary]], path: str | Path, title: str = "") -> Path:
    """Save ``convergence_figure`` as a PNG (e.g. PD online vs SPD, like Fig. 5-5)."""
    return _save(convergence_figure(series, title), path)


def tracking_figure(traces: Sequence[IterationTrace], title: str = "") -> Figure:
    """X, Y, Z and psi against the desired values for chosen iterations (Fig. 5-6), and below them each
    axis's error e = xd - x in mm: on a 10 m climb or a 2 m circle the millimetres the table reports are
    too small to see against the path itself."""
    if not traces:
        raise ValueError("tracking_figure needs at least one trace")
    fig = _new_figure(12.0, 10.0)
    # six columns: X and Y; Z and yaw (P); the three errors, e_x (a), e_y (b), e_z (c)
    panels = fig.subplot_mosaic("XXXYYY;ZZZPPP;aabbcc", sharex=True)
    path_axes = [panels[name] for name in "XYZP"]
    error_axes = [panels[name] for name in "abc"]
    ref = traces[0]
    desired = (ref.pos_d_m[:, 0], ref.pos_d_m[:, 1], ref.pos_d_m[:, 2], np.degrees(ref.desired_yaw_rad))
    names = (("X (north)", "X (m)"), ("Y (east)", "Y (m)"), ("Z (up)", "Z (m)"), (r"yaw $\psi$", r"$\psi$ (deg)"))
    for j, tr in enumerate(traces):
        colour = SERIES_COLOURS[j % len(SERIES_COLOURS)]
        actual = (tr.pos_m[:, 0], tr.pos_m[:, 1], tr.pos_m[:, 2], np.degrees(tr.angles_rad[:, 2]))
        for ax, y in zip(path_axes, actual, strict=True):
            ax.plot(tr.t_s, y, color=colour, lw=1.4, alpha=0.9, label=tr.display_label)
        for ax, e_m in zip(error_axes, tr.error_m.T, strict=True):
            ax.plot(tr.t_s, 1e3 * e_m, color=colour, lw=1.2, alpha=0.9, label=tr.display_label)
    for ax, yd, (name, unit) in zip(path_axes, desired, names, strict=True):
        ax.plot(ref.t_s, yd, color="k", ls="--", lw=1.6, label="desired")
        _style(ax, name, unit)
    for ax, axis in zip(error_axes, "XYZ", strict=True):
        ax.axhline(0.0, color="k", ls="--", lw=1.0)
        _style(ax, f"{axis} error, desired - actual", f"$e_{axis.lower()}$ (mm)", "time (s)")
    handles, labels = path_axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", title="iteration", framealpha=0.9)
    fig.suptitle(title or "Tracking: actual vs desired", fontsize=13, fontweight="bold")
    return fig


def plot_tracking(traces: Sequence[IterationTrace], path: str | Path, title: str = "") -> Path:
    """Save ``tracking_figure`` as a PNG."""
    return _save(tracking_figure(traces, title), path)


def rotors_figure(
    trace: IterationTrace, omega_max_rad_s: float = 279.0, hover_omega_rad_s: float | None = None, title: str = ""
) -> Figure:
    """The four rotor speeds of one iteration with the Omega_max limit line (Fig. 5-8)."""
    if trace.rotor_omega_rad_s is None:
        raise ValueError(f"iteration {trace.k} has no rotor speeds (unknown for this vehicle)")
    if not (math.isfinite(omega_max_rad_s) and omega_max_rad_s > 0):
        raise ValueError(f"omega_max_rad_s must be finite and > 0, got {omega_max_rad_s}")
    fig = _new_figure(11.0, 6.5)
    axes = fig.subplots(2, 2, sharex=True, sharey=True).ravel()
    omega = trace.rotor_omega_rad_s
    finite = omega[np.isfinite(omega)]
    top = 1.08 * max(omega_max_rad_s, float(finite.max()) if finite.size else 0.0)
    for i, ax in enumerate(axes):
        ax.plot(trace.t_s, omega[:, i], color=SERIES_COLOURS[i], lw=1.4, label=f"rotor {i + 1}")
        ax.axhline(omega_max_rad_s, color="#d62728", ls="--", lw=1.2,
                   label=rf"limit $\Omega_{{max}}$ = {omega_max_rad_s:g} rad/s" if i == 0 else None)
        if hover_omega_rad_s is not None:
            ax.axhline(hover_omega_rad_s, color="0.45", ls=":", lw=1.2,
                       label=f"hover {hover_omega_rad_s:.1f} rad/s" if i == 0 else None)
        col = omega[:, i][np.isfinite(omega[:, i])]
        span = f"{col.min():.1f} to {col.max():.1f} rad/s" if col.size else "no data"
        _style(ax, f"rotor {i + 1}  ({span})", r"$\Omega_{%d}$ (rad/s)" % (i + 1))
        ax.set_ylim(0.0, top)
    for ax in axes[2:]:
        ax.set_xlabel("time (s)")
    limit_handles = [h for h, lab in zip(*axes[0].get_legend_handles_labels(), strict=True)
                     if not lab.startswith("rotor")]
    fig.legend(handles=limit_handles, loc="outside lower center", ncol=2, framealpha=0.9)
    fig.suptitle(title or f"Rotor speeds, {trace.display_label}", fontsize=13, fontweight="bold")
    return fig


def plot_rotors(
    trace: IterationTrace,
    path: str | Path,
    omega_max_rad_s: float = 279.0,
    hover_omega_rad_s: float | None = None,
    title: str = "",
) -> Path:
    """Save ``rotors_figure`` as a PNG."""
    return _save(rotors_figure(trace, omega_max_rad_s, hover_omega_rad_s, title), path)
