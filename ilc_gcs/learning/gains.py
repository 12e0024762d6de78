"""The quadrotor learner's gains: feedback (eqs. 4.79-4.82, sampled) and learning, apart."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .qfilter import QFilter


def _check_xyz(what: str, kp_xyz: tuple[float, ...], kd_xyz: tuple[float, ...]) -> None:
    if len(kp_xyz) != 3 or len(kd_xyz) != 3:
        raise ValueError(f"{what} gains need 3 entries each (x, y, z), got {len(kp_xyz)} and {len(kd_xyz)}")
    if not all(math.isfinite(v) and v >= 0 for v in (*kp_xyz, *kd_xyz)):
        raise ValueError(f"{what} gains must be finite and >= 0")


@dataclass(frozen=True)
class OuterGains:
    """Outer-loop gains on (x, y, z): the first three of eq. 5.1's six, K_don separately.

    Defaults suit a 100 Hz sampled link (ERRATA, 'continuous-time gains versus a sampled link'):
    Kd_z = 3 keeps g T Kd_z well inside the zero-order-hold stability bound of 2.
    """

    kp_xyz: tuple[float, float, float] = (2.0, 2.0, 12.0)
    kd_xyz: tuple[float, float, float] = (2.0, 2.0, 3.0)

    def __post_init__(self) -> None:
        _check_xyz("outer", self.kp_xyz, self.kd_xyz)


@dataclass(frozen=True)
class LearningGains:
    """Learning gains on (x, y, z) apart from the feedback gains: the offline PD terms of eq. 4.10
    (eq. 4.3), u_(k+1)(t) += Kp_l e_k(t + L) + Kd_l de_k(t + L), mapped onto the channels as the
    feedback gains are (u1: g Kp_z, g Kd_z; u_x, du_x: Kp_x, Kd_x; ...), Q-filtered before use.
    Units as ``OuterGains`` (Kp 1/s^2, Kd 1/s). Zero (the default): the thesis's online laws."""

    kp_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kd_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _check_xyz("learning", self.kp_xyz, self.kd_xyz)

    def per_channel(self, g: float) -> tuple[list[float], list[float]]:
        """(Kp, Kd) per channel (u1, ux, uy, dux, duy), as the feedback gains map."""
        return per_channel(self.kp_xyz, self.kd_xyz, g)


def per_channel(kp_xyz: tuple[float, float, float], kd_xyz: tuple[float, float, float],
                g: float) -> tuple[list[float], list[float]]:
    """(Kp, Kd) on (x, y, z) as per-channel gains of (u1, ux, uy, dux, duy): u1 is specific thrust,
    so its gains carry g (quad_learner's table of channels)."""
    kx, ky, kz = kp_xyz
    dx, dy, dz = kd_xyz
    return [g * kz, kx, ky, kx, ky], [g * dz, dx, dy, dx, dy]


def velocity_noise_kp_on(kp_on: tuple[float, ...], scale: float) -> tuple[float, ...]:
    """The online Kp per channel (u1, ux, uy, dux, duy) with the x-y position gains (Kp_x, Kp_y on ux, uy,
    dux, duy) times ``scale``: at low frequency a PD loop's position follows Kd / Kp times its velocity
    estimate's error (LearnerConfig ``velocity_noise_kp_xy_scale``)."""
    return (kp_on[0], *(scale * v for v in kp_on[1:5]))


def stiffened_note(velocity_noise_m_s: float, scale: float, kp_xy: float, k: int, qfilter: QFilter | None) -> str:
    """The operator's line when velocity_noise_kp_on first acts (iteration k), with the Q-filter then in use."""
    q = "" if qfilter is None else f", Q-filter {qfilter.cutoff_hz:g} Hz"
    return (f"velocity noise seen ({1e3 * velocity_noise_m_s:.1f} mm/s): x-y position gains x{scale:g} from iteration "
            f"{k} (Kp_x, Kp_y {scale * kp_xy:g} 1/s^2{q}; [learner] velocity_noise_kp_xy_scale, "
            "velocity_noise_qfilter_hz)")
