"""The per-iteration summary record (Table 5-1 columns), shared by every runner."""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

SUMMARY_FIELDS = ("k", "e_x_m", "e_y_m", "e_z_m", "phi_deg", "theta_deg", "psi_deg", "sim_time_s", "wall_time_s")


@dataclass(frozen=True)
class TableRow:
    """A row of Table 5-1: iteration k, max |error| per axis (m) and max |angle| per axis (deg)."""

    k: int
    e_x_m: float
    e_y_m: float
    e_z_m: float
    phi_deg: float
    theta_deg: float
    psi_deg: float


@dataclass(frozen=True)
class IterationSummary(TableRow):
    """Max |error| and max |angle| of one iteration (a Table 5-1 row), and how it was flown."""

    sim_time_s: float
    wall_time_s: float
    aborted: bool = False
    note: str = ""
    true_max_position_error_m: float | None = None   # sim only: against the vehicle's ground truth
    saturated_fraction: float | None = None          # of the iteration's samples, any rotor at a limit

    @property
    def max_position_error_m(self) -> float:
        return max(self.e_x_m, self.e_y_m, self.e_z_m)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def progress_line(self, label: str = "") -> str:
        head = f"{label} " if label else ""
        flag = "  ABORTED: " + self.note if self.aborted else ""
        if self.saturated_fraction is not None:
            flag = f"  sat {100 * self.saturated_fraction:.0f} %" + flag
        if self.true_max_position_error_m is not None:
            flag = f"  true |e| {self.true_max_position_error_m:.3e} m" + flag
        return (
            f"{head}iter {self.k:3d}  |e_x| {self.e_x_m:.3e} m  |e_y| {self.e_y_m:.3e} m  |e_z| {self.e_z_m:.3e} m"
            f"  |phi| {self.phi_deg:.3e}  |theta| {self.theta_deg:.3e}  |psi| {self.psi_deg:.3e} deg"
            f"  sim {self.sim_time_s:.2f} s  wall {self.wall_time_s:.3f} s{flag}"
        )


def summarize(
    k: int,
    error_xyz_m: NDArray[np.float64],
    angles_rad: NDArray[np.float64],
    sim_time_s: float,
    wall_time_s: float,
) -> IterationSummary:
    """Build a summary from (N, 3) position errors and (N, 3) roll/pitch/yaw samples."""
    e = np.max(np.abs(np.asarray(error_xyz_m)), axis=0)
    a = np.degrees(np.max(np.abs(np.asarray(angles_rad)), axis=0))
    return IterationSummary(
        k=k, e_x_m=float(e[0]), e_y_m=float(e[1]), e_z_m=float(e[2]),
        phi_deg=float(a[0]), theta_deg=float(a[1]), psi_deg=float(a[2]),
        sim_time_s=float(sim_time_s), wall_time_s=float(wall_time_s),
    )


@dataclass(frozen=True)
class RunReport:
    """What ``--json PATH`` writes: the run's identity plus one summary per iteration."""

    mission: str
    law: str
    gains: dict[str, list[float]]
    iterations: list[IterationSummary] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "mission": self.mission,
            "law": self.law,
            "gains": self.gains,
            "iterations": [it.to_dict() for it in self.iterations],
            **self.extra,
        }

    def write_json(self, path: str | Path) -> None:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        data = self.to_dict()
        for it in data["iterations"]:
            for key in list(it):
                it[key] = clean(it[key])
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2))
