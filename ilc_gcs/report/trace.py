"""One iteration's time histories, as a runner or the ground station recorded them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class IterationTrace:
    """Iteration ``k``: actual and desired position (thesis frame, Z up), attitude, rotor speeds.

    ``angles_rad`` holds (phi, theta, psi) per sample; ``rotor_omega_rad_s`` is (N, 4)
    or None when the rotor speeds are unknown (a foreign vehicle).
    """

    k: int
    t_s: FloatArray
    pos_m: FloatArray
    pos_d_m: FloatArray
    angles_rad: FloatArray
    rotor_omega_rad_s: FloatArray | None = None
    label: str = ""
    yaw_d_rad: FloatArray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or n < 1:
            raise ValueError(f"t_s must be a non-empty 1-D array, got shape {t.shape}")
        object.__setattr__(self, "t_s", t)
        shapes = {"pos_m": 3, "pos_d_m": 3, "angles_rad": 3, "rotor_omega_rad_s": 4}
        for name, cols in shapes.items():
            value = getattr(self, name)
            if value is None and name == "rotor_omega_rad_s":
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (n, cols):
                raise ValueError(f"{name} must have shape ({n}, {cols}), got {arr.shape}")
            object.__setattr__(self, name, arr)
        if self.yaw_d_rad is not None:
            yaw_d = np.asarray(self.yaw_d_rad, dtype=float)
            if yaw_d.shape != (n,):
                raise ValueError(f"yaw_d_rad must have shape ({n},), got {yaw_d.shape}")
            object.__setattr__(self, "yaw_d_rad", yaw_d)

    @property
    def error_m(self) -> FloatArray:
        """Desired minus actual position, (N, 3), the listing's e = xd - x."""
        return self.pos_d_m - self.pos_m

    @property
    def desired_yaw_rad(self) -> FloatArray:
        """Desired psi; 0 (the thesis's psi_d) unless the trace carries one."""
        return self.yaw_d_rad if self.yaw_d_rad is not None else np.zeros_like(self.t_s)

    @property
    def display_label(self) -> str:
        return self.label or f"k = {self.k}"
