"""Sec. 4.3's comparison study: the 2x2 nonlinear time-varying system under P, D, PD and SPD ILC.

Plant (sec. 4.3, after [52]), iteration index k (0 for the first run)::

    x1' = sin(x2) x1 + (1 + sin(x1)) x2 + u1 + a_k cos(2 pi f0 t)
    x2' = (2 - 5t) x1 + (-3 - 2t) x2 + 2 u2 + 2 a_k cos(4 pi f0 t)
    y1 = 4 x1 + a_k sin(2 pi f0 t),  y2 = x2 + 2 a_k sin(4 pi f0 t),   a_k = 0.5 + k alpha0

y_d = 12 t^2 (1 - t) on [0, 1], x_k(0) = 0. Gains: K_poff = K_doff = K_off diag(0.25, 0.5),
K_pon = K_don = K_on diag(0.5, 2.5). The law is eq. 4.10 through :class:`PDILC`.

The thesis's online terms are continuous feedback. Here they are evaluated at every grid
sample (dt = 1 ms) and held over the sample (zero-order hold); each hold interval is one RK4
step. The online error rate is de = y_d' - y' with y' = C x' + xi' taken from the model's
state derivative (and the noise's analytic rate), not from differencing. Since CB != 0 the
online D term is an algebraic loop (u appears in y'); it is solved exactly at each sample,
u_j = [ff_j + s Kp_j e_j + s Kd_j (y_d'_j - r_j)] / (1 + s Kd_j c_j b_j), which is what a
continuous D-type online law means (the (I + K_don CB)^-1 of eq. 4.6).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ilc_gcs.learning.laws import PDILC, LawConfig, PDGains, gains_for_law
from ilc_gcs.learning.memory import IterationMemory
from ilc_gcs.learning.schedules import make_schedule

B_DIAG = (1.0, 2.0)
C_DIAG = (4.0, 1.0)
K_OFF_DIAG = (0.25, 0.5)
K_ON_DIAG = (0.5, 2.5)
CHANNELS = ("y1", "y2")
FIG43_K_ON = (1.0, 5.0, 10.0)
FIG44_LAWS = ("pd_off", "pd_on", "pd_onoff", "spd")
NOISE_ALPHA0 = {"repetitive": 0.0, "varying": 5.0}


@dataclass(frozen=True)
class MimoConfig:
    """Numerics and the fixed parameters of sec. 4.3."""

    f0_hz: float = 5.0
    dt_s: float = 1e-3
    t_end_s: float = 1.0
    spd_schedule: str = "k"  # eq. 4.84
    fig44_k_on: float = 1.0  # sec. 4.3 does not say which K_on Fig. 4-4 uses; K_on = 1 is SPD's K(0)
    fig44_k_off: float = 1.0  # "K_off = 1 is the optimal choice"
    iterations: int = 10

    def __post_init__(self) -> None:
        if not (self.dt_s > 0 and self.t_end_s > self.dt_s and self.f0_hz > 0):
            raise ValueError("MIMO benchmark needs dt_s > 0, t_end_s > dt_s and f0_hz > 0")
        if self.iterations < 2:
            raise ValueError(f"MIMO benchmark needs at least 2 iterations, got {self.iterations}")


@dataclass(frozen=True)
class MimoRun:
    """Max |e_1| and max |e_2| over [0, T] for each iteration (index 0 = first run)."""

    law: str
    k_on: float
    k_off: float
    alpha0: float
    e1_max: tuple[float, ...]
    e2_max: tuple[float, ...]


def mimo_gains(law: str, k_on: float, k_off: float) -> PDGains:
    """Sec. 4.3's gain matrices (diagonal), with the terms a law does not use set to zero."""
    on = [k_on * g for g in K_ON_DIAG]
    off = [k_off * g for g in K_OFF_DIAG]
    return gains_for_law(law, kp=on, kd=on, kp_off=off, kd_off=off)


def _f(x1: float, x2: float, t: float, u1: float, u2: float, amp: float, w: float) -> tuple[float, float]:
    """State derivative of the sec. 4.3 plant with the disturbance eta_k."""
    return (math.sin(x2) * x1 + (1.0 + math.sin(x1)) * x2 + u1 + amp * math.cos(w * t),
            (2.0 - 5.0 * t) * x1 + (-3.0 - 2.0 * t) * x2 + 2.0 * u2 + 2.0 * amp * math.cos(2.0 * w * t))


def _rk4(x1: float, x2: float, t: float, h: float, u1: float, u2: float, amp: float, w: float) -> tuple[float, float]:
    """One classical RK4 step with the input held."""
    a1, a2 = _f(x1, x2, t, u1, u2, amp, w)
    b1, b2 = _f(x1 + 0.5 * h * a1, x2 + 0.5 * h * a2, t + 0.5 * h, u1, u2, amp, w)
    c1, c2 = _f(x1 + 0.5 * h * b1, x2 + 0.5 * h * b2, t + 0.5 * h, u1, u2, amp, w)
    d1, d2 = _f(x1 + h * c1, x2 + h * c2, t + h, u1, u2, amp, w)
    return (x1 + h / 6.0 * (a1 + 2 * b1 + 2 * c1 + d1), x2 + h / 6.0 * (a2 + 2 * b2 + 2 * c2 + d2))


def _run_iteration(law: PDILC, t_s: np.ndarray, amp: float, w: float) -> tuple[float, float, np.ndarray]:
    """One run from x = 0; returns max |e_1|, max |e_2| and the applied input (N, 2)."""
    s = law.begin_iteration()
    kp, kd = np.asarray(law.gains.kp_on), np.asarray(law.gains.kd_on)
    x1 = x2 = 0.0
    e1m = e2m = 0.0
    n = len(t_s)
    applied = np.empty((n, 2))
    cb = (C_DIAG[0] * B_DIAG[0], C_DIAG[1] * B_DIAG[1])
    for i in range(n):
        t = float(t_s[i])
        yd, yd_dot = 12.0 * t * t * (1.0 - t), 24.0 * t - 36.0 * t * t
        sw, s2w, cw, c2w = math.sin(w * t), math.sin(2 * w * t), math.cos(w * t), math.cos(2 * w * t)
        e = (yd - (C_DIAG[0] * x1 + amp * sw), yd - (C_DIAG[1] * x2 + 2.0 * amp * s2w))
        f1, f2 = _f(x1, x2, t, 0.0, 0.0, amp, w)  # drift + disturbance, input excluded
        r = (C_DIAG[0] * f1 + amp * w * cw, C_DIAG[1] * f2 + 4.0 * amp * w * c2w)  # y' without the input
        ff = law.feedforward(i)
        u = [(ff[j] + s * kp[j] * e[j] + s * kd[j] * (yd_dot - r[j])) / (1.0 + s * kd[j] * cb[j]) for j in (0, 1)]
        de = np.array([yd_dot - r[j] - cb[j] * u[j] for j in (0, 1)])
        applied[i] = law.input(i, np.array(e), de)  # = ff + s (Kp e + Kd de), eq. 4.10
        e1m, e2m = max(e1m, abs(e[0])), max(e2m, abs(e[1]))
        if i + 1 < n:
            x1, x2 = _rk4(x1, x2, t, float(t_s[i + 1]) - t, applied[i, 0], applied[i, 1], amp, w)
            if not (math.isfinite(x1) and math.isfinite(x2)):
                law.abort_iteration()
                return math.inf, math.inf, applied
    law.end_iteration(max(e1m, e2m))
    return e1m, e2m, applied


def simulate_mimo(law: str, k_on: float, k_off: float, alpha0: float, iterations: int,
                  config: MimoConfig | None = None) -> MimoRun:
    """Run ``iterations`` ILC iterations of ``law`` on the sec. 4.3 plant; noise a_k = 0.5 + k alpha0."""
    cfg = config or MimoConfig()
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    n = int(round(cfg.t_end_s / cfg.dt_s)) + 1
    t_s = np.linspace(0.0, cfg.t_end_s, n)
    schedule = make_schedule(cfg.spd_schedule) if law.startswith("spd") else make_schedule("const")
    ilc = PDILC(mimo_gains(law, k_on, k_off), IterationMemory.zeros(t_s, CHANNELS), LawConfig(schedule=schedule))
    w = 2.0 * math.pi * cfg.f0_hz
    e1s: list[float] = []
    e2s: list[float] = []
    for k in range(iterations):
        e1, e2, _ = _run_iteration(ilc, t_s, 0.5 + k * alpha0, w)
        e1s.append(e1)
        e2s.append(e2)
        if not math.isfinite(e1):
            e1s += [math.inf] * (iterations - k - 1)
            e2s += [math.inf] * (iterations - k - 1)
            break
    return MimoRun(law, float(k_on), float(k_off), float(alpha0), tuple(e1s), tuple(e2s))


def run_mimo(law: str, k_on: float, k_off: float, alpha0: float, iterations: int) -> list[float]:
    """Max |e_1| per iteration (Figs. 4-3, 4-4 plot y_1); :func:`simulate_mimo` also gives |e_2|."""
    return list(simulate_mimo(law, k_on, k_off, alpha0, iterations).e1_max)


# ------------------------------------------------------------------ qualitative checks

CONVERGED_LEVEL = 0.05  # max|e1| level for "iterations to converge" (about 3% of max y_d = 16/9)


def log_area(errors: tuple[float, ...] | list[float]) -> float:
    """Mean log10 of max|e1| over the iterations: lower means faster convergence.

    The learned error settles on a floor set by the zero-order hold (about 19.5 dt for e1,
    equal for all converging laws), so final errors tie; the area under the log curve ranks
    the transients without picking a level.
    """
    return float(np.mean(np.log10(np.asarray(errors, dtype=float))))


def iterations_to(errors: tuple[float, ...] | list[float], level: float = CONVERGED_LEVEL) -> int | None:
    """First iteration (1-based) whose max|e1| is below ``level``, or None."""
    return next((k for k, e in enumerate(errors, start=1) if e < level), None)


def _dominates(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """a's error is below b's at every iteration."""
    return all(x < y for x, y in zip(a, b, strict=True))


def _checks(fig43: list[MimoRun], fig44: list[MimoRun], spd_k_on: dict[float, dict[str, float]]
            ) -> tuple[dict[str, bool], dict[str, str]]:
    p = {r.k_on: r.e1_max for r in fig43 if r.law == "p_on"}
    d = {r.k_on: r.e1_max for r in fig43 if r.law == "d_on"}
    gains = sorted(p)
    rep = {r.law: r.e1_max for r in fig44 if r.alpha0 == NOISE_ALPHA0["repetitive"]}
    var = {r.law: r.e1_max for r in fig44 if r.alpha0 == NOISE_ALPHA0["varying"]}
    not_off = [law for law in FIG44_LAWS if law != "pd_off"]
    not_spd = [law for law in FIG44_LAWS if law != "spd"]
    checks = {
        "d_below_p_every_iteration": all(_dominates(d[g], p[g]) for g in gains),
        "higher_k_on_faster_p": all(log_area(p[a]) > log_area(p[b]) for a, b in pairwise(gains)),
        "higher_k_on_faster_d": all(log_area(d[a]) > log_area(d[b]) for a, b in pairwise(gains)),
        "pd_off_worst": all(max(rep["pd_off"]) > max(rep[o]) and log_area(rep["pd_off"]) > log_area(rep[o])
                            for o in not_off),
        "spd_fastest": all(log_area(rep["spd"]) < log_area(rep[o]) for o in not_spd),
        "spd_fastest_varying_noise": all(log_area(var["spd"]) < log_area(var[o]) for o in not_spd),
        "spd_fastest_at_every_k_on": all(all(a["spd"] < a[o] for o in not_spd) for a in spd_k_on.values()),
        "varying_noise_larger": all(_dominates(rep[law][1:], var[law][1:]) for law in FIG44_LAWS),
    }
    meaning = {
        "d_below_p_every_iteration": "Fig. 4-3: at each K_on, D-type online max|e1| < P-type's at every iteration",
        "higher_k_on_faster_p": "Fig. 4-3: P-type log-area decreases as K_on goes 1 -> 5 -> 10",
        "higher_k_on_faster_d": "Fig. 4-3: D-type log-area decreases as K_on goes 1 -> 5 -> 10",
        "pd_off_worst": "Fig. 4-4, repetitive: PD offline has the highest peak and the largest log-area",
        "spd_fastest": "Fig. 4-4, repetitive, K_on = fig44_k_on: SPD has the smallest log-area",
        "spd_fastest_varying_noise": "Fig. 4-4, varying: SPD has the smallest log-area",
        "spd_fastest_at_every_k_on": "sensitivity: SPD has the smallest log-area (repetitive) at K_on = 1, 5 and 10",
        "varying_noise_larger": "Fig. 4-4: varying-noise max|e1| > repetitive at every iteration k >= 2, all laws",
    }
    return checks, meaning


# ------------------------------------------------------------------ figures and report

def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _plot_fig43(runs: list[MimoRun], path: Path) -> None:
    fig = _figure(9.0, 4.8)
    ax = fig.add_subplot()
    colours = {1.0: "tab:blue", 5.0: "tab:green", 10.0: "tab:red"}
    for r in runs:
        k = np.arange(1, len(r.e1_max) + 1)
        style = "--s" if r.law == "p_on" else "-o"
        ax.semilogy(k, r.e1_max, style, color=colours.get(r.k_on, "k"), ms=4,
                    label=f"{'P' if r.law == 'p_on' else 'D'}-type, $K_{{on}}$ = {r.k_on:g}")
    ax.set(title="Online ILC on the sec. 4.3 MIMO system, repetitive noise (cf. Fig. 4-3)",
           xlabel="iteration k", ylabel=r"max $|e_1|$ over t in [0, 1]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, format="png")


def _plot_fig44(runs: list[MimoRun], path: Path) -> None:
    fig = _figure(11.0, 4.6)
    names = {"pd_off": "PD offline", "pd_on": "PD online", "pd_onoff": "PD online-offline", "spd": "SPD"}
    for col, (noise, alpha0) in enumerate(NOISE_ALPHA0.items()):
        ax = fig.add_subplot(1, 2, col + 1)
        for r in (r for r in runs if r.alpha0 == alpha0):
            ax.semilogy(np.arange(1, len(r.e1_max) + 1), r.e1_max, "-o", ms=4, label=names[r.law])
        ax.set(title=rf"PD family, {noise} noise ($\alpha_0$ = {alpha0:g}) (cf. Fig. 4-4)",
               xlabel="iteration k", ylabel=r"max $|e_1|$ over t in [0, 1]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, format="png")


def _row(r: MimoRun) -> dict:
    return asdict(r) | {"e1_max": list(r.e1_max), "e2_max": list(r.e2_max), "log_area": log_area(r.e1_max),
                        "iterations_to_level": iterations_to(r.e1_max)}


def mimo_report(out_dir: str | Path, config: MimoConfig | None = None) -> dict:
    """Run the Fig. 4-3 and Fig. 4-4 analogues, write two PNGs in ``out_dir``, return the numbers."""
    cfg = config or MimoConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    fig43 = [simulate_mimo(law, k_on, 0.0, NOISE_ALPHA0["repetitive"], cfg.iterations, cfg)
             for k_on in FIG43_K_ON for law in ("p_on", "d_on")]
    fig44 = [simulate_mimo(law, cfg.fig44_k_on, cfg.fig44_k_off, alpha0, cfg.iterations, cfg)
             for alpha0 in NOISE_ALPHA0.values() for law in FIG44_LAWS]
    spd_k_on = {k_on: {law: log_area(simulate_mimo(law, k_on, cfg.fig44_k_off, 0.0, cfg.iterations, cfg).e1_max)
                       if k_on != cfg.fig44_k_on else log_area(next(r.e1_max for r in fig44
                                                                     if r.law == law and r.alpha0 == 0.0))
                       for law in FIG44_LAWS} for k_on in FIG43_K_ON}
    paths = {"fig4_3": out / "mimo_fig4_3_p_vs_d_online.png", "fig4_4": out / "mimo_fig4_4_pd_family.png"}
    _plot_fig43(fig43, paths["fig4_3"])
    _plot_fig44(fig44, paths["fig4_4"])
    checks, meaning = _checks(fig43, fig44, spd_k_on)
    return {
        "system": "thesis sec. 4.3 2x2 nonlinear time-varying system, y_d = 12 t^2 (1 - t)",
        "config": asdict(cfg),
        "gains": {"K_off_diag": list(K_OFF_DIAG), "K_on_diag": list(K_ON_DIAG)},
        "noise_alpha0": dict(NOISE_ALPHA0),
        "converged_level": CONVERGED_LEVEL,
        "fig4_3": [_row(r) for r in fig43],
        "fig4_4": [_row(r) | {"noise": "repetitive" if r.alpha0 == 0 else "varying"} for r in fig44],
        "log_area_by_k_on_repetitive": {f"{k:g}": v for k, v in spd_k_on.items()},
        "checks": {k: bool(v) for k, v in checks.items()},
        "check_meaning": meaning,
        "all_checks_hold": bool(all(checks.values())),
        "notes": ["online feedback is a 1 ms zero-order hold with the D-term algebraic loop solved exactly;"
                  " converged errors sit on an O(dt) hold floor (about 0.019 for e1 at 1 ms), equal for all laws",
                  "Fig. 4-4's K_on is not given in sec. 4.3; fig44_k_on = 1 (SPD's K(0)) was chosen before running",
                  "SPD is online-only with s(k) = k (eq. 4.84); the noise index k is 0 in the first run"],
        "figures": {k: str(p) for k, p in paths.items()},
        "wall_time_s": time.perf_counter() - start,
    }
