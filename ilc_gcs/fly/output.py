"""End-of-run output of ``ilc-gcs fly``: the per-iteration table, plots, the JSON run report, memory."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from protocol.summary import RunReport

from ..learning.memory import IterationMemory
from ..report.table import format_table
from ..report.trace import IterationTrace
from .runner import FlyResult


def table_text(result: FlyResult, title: str) -> str:
    """The run's Table 5-1 style table, with a title."""
    return format_table(result.summaries, title) if result.summaries else f"{title}\n(no iterations flown)"


def write_plots(result: FlyResult, directory: Path, label: str, title: str) -> list[Path]:
    """convergence.png (every iteration) and tracking.png (first, middle and last completed ones)."""
    from ..report.plots import plot_convergence, plot_tracking  # matplotlib: ~0.6 s to import, only for --plots
    directory.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    if result.summaries:
        out.append(plot_convergence({label: result.summaries}, directory / "convergence.png", title))
    done = result.outcomes
    if done:
        picks = sorted({0, len(done) // 2, len(done) - 1})
        traces = [IterationTrace(done[j].summary.k, done[j].t_s, done[j].pos_m, done[j].pos_d_m,
                                 done[j].angles_rad, None, label=f"k={done[j].summary.k}") for j in picks]
        out.append(plot_tracking(traces, directory / "tracking.png", title))
    return out


def write_report(result: FlyResult, path: Path, mission: str, law: str, gains: dict[str, list[float]],
                 extra: dict[str, Any]) -> None:
    """protocol.summary.RunReport, one record per iteration flown (aborted ones flagged)."""
    info = {"vehicle": result.vehicle, "lockstep": result.lockstep, "sim_time_s": result.sim_time_s,
            "wall_time_s": result.wall_time_s, "speed_ratio": result.speed_ratio,
            "abort_reason": result.abort_reason, "completed_iterations": len(result.outcomes),
            "late_setpoints": result.late_setpoints, "setpoints": result.setpoints, "reflights": result.reflights,
            "stall_reflights": result.stall_reflights, "latency_reflights": result.latency_reflights,
            "setpoint_latency_ms": [{"k": k, "max": mx, "worst_mean": mean, "learned": learned}
                                    for k, mx, mean, learned in result.latencies_ms],
            **extra}
    RunReport(mission, law, gains, list(result.summaries), info).write_json(path)


def write_failure_report(path: Path, mission: str, exit_status: int, reason: str) -> None:
    """The report of a run that flew nothing (bad input, link or vehicle refused): exit status and reason."""
    RunReport(mission, "", {}, [], {"exit_status": exit_status, "reason": reason, "abort_reason": reason,
                                     "completed_iterations": 0}).write_json(path)


def profile_report(profile: Any) -> dict[str, Any]:
    """What a real-vehicle profile measured and chose (rest noise, settle criterion, gains), if it has them."""
    out: dict[str, Any] = {}
    noise = getattr(profile, "noise", None)
    if noise is not None:
        out["rest_noise"] = {"position_sd_m": list(noise.position_sd_m),
                             "velocity_mean_m_s": list(noise.velocity_mean_m_s),
                             "velocity_sd_m_s": list(noise.velocity_sd_m_s), "samples": noise.samples,
                             "duration_s": noise.duration_s, "detrended": noise.detrended}
    hover = getattr(profile, "hover_noise", None)
    if hover is not None:
        out["hover_noise"] = {"position_rms_m": list(hover.position_rms_m), "speed_rms_m_s": hover.speed_rms_m_s,
                              "tilt_rms_deg": float(np.degrees(hover.tilt_rms_rad)), "samples": hover.samples}
    settle = getattr(profile, "settle", None)
    if settle is not None:
        out["settle"] = {"position_tol_m": settle.position_tol_m, "axis_tol_m": list(settle.position_tols_m()),
                         "speed_tol_m_s": settle.speed_tol_m_s,
                         "tilt_tol_deg": float(np.degrees(settle.tilt_tol_rad)), "hold_s": settle.hold_s}
    return out


def save_memory(memory: IterationMemory, path: Path) -> None:
    """The learner's memory as .npz (t_s, channels, u, e, de, k): a local sink for inspection and tests."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, t_s=memory.t_s, channels=np.array(memory.channels), u=memory.u, e=memory.e, de=memory.de,
                 k=np.array(memory.k))
    tmp.replace(path)               # atomic: readers never see half a file
