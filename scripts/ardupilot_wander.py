#!/usr/bin/env python3
"""What ArduCopter's estimate adds to the stall: its wander against the simulator's truth, and where each
iteration starts (docs/real_autopilots.md, "Our plant, calibrated").

Reads one ``ilc-gcs fly --vehicle ardupilot`` run against ArduCopter SITL:

- the ground station's tlog (``--tlog``): LOCAL_POSITION_NED, the EKF's estimate the learner sees;
- ArduCopter's dataflash log (``logs/*.BIN`` in the SITL's directory, written while armed): SIM2's PN/PE/PD
  (the simulator's truth, m from home, 400 Hz; SIM's Alt is in whole cm);
- the stored iterations (``--store-root``'s ``iter/K`` records): per-axis errors and each start offset.

It prints, per iteration, the max error per axis (x N, y E, z up, mm) and where it starts (e(0)); then, for
estimate minus truth during the armed time (the z part less its fitted height scale), per axis: the sd by
window (1, 3, 10 s, about each window's mean), and a first-order Gauss-Markov fit (sigma, time constant)
of its autocorrelation; with ``--rest-json`` (from scripts/rest_noise_windows.py) the same for the estimate at
rest, where the truth is still. Sim-only: a real vehicle has no truth.

    python scripts/real_sitl.py ardupilot --workdir DIR -- ilc-gcs fly --vehicle ardupilot --mission takeoff \\
        --tlog T.tlog --store-root S --json R.json
    python scripts/ardupilot_wander.py --tlog T.tlog --bin DIR/logs/00000001.BIN --store-root S
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pymavlink import DFReader, mavutil
from scipy.optimize import curve_fit

from ilc_gcs.missions.polynomial import unit_quintic
from protocol.records import decode_record

WINDOWS_S = (1.0, 3.0, 10.0)
RESAMPLE_HZ = 10.0
MAX_LAG_S = 20.0
AXES = ("N", "E", "D")


def estimate_from_tlog(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(t_s boot time, (n, 3) N/E/D m) of LOCAL_POSITION_NED, one per stamp."""
    link = mavutil.mavlink_connection(str(path))
    rows: dict[int, tuple[float, float, float]] = {}
    while (m := link.recv_match(type="LOCAL_POSITION_NED")) is not None:
        rows[m.time_boot_ms] = (m.x, m.y, m.z)
    t = np.array(sorted(rows), dtype=float)
    return t * 1e-3, np.array([rows[int(k)] for k in t])


def truth_from_bin(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(t_s, (n, 3) N/E/D m) of the simulator's truth: SIM2's PN, PE, PD (PD about its first value)."""
    log = DFReader.DFReader_binary(str(path))
    rows = []
    while (m := log.recv_match(type="SIM2")) is not None:
        rows.append((m.TimeUS * 1e-6, m.PN, m.PE, m.PD))
    a = np.array(rows)
    a[:, 3] -= a[0, 3]
    return a[:, 0], a[:, 1:]


def gauss_markov_fit(segments: NDArray[np.float64], dt_s: float, max_lag_s: float = MAX_LAG_S,
                     order: int = 1) -> tuple[float, float]:
    """(sigma, tau_s) of a Gauss-Markov process fitted (least squares) to the autocovariance of ``segments``
    ((k, n): k stretches of one series, about their common mean) up to ``max_lag_s``: first order
    sigma^2 exp(-|l| / tau), second order (two equal poles) sigma^2 (1 + |l| / tau) exp(-|l| / tau)."""
    x = np.atleast_2d(segments) * 1e3              # in mm: the fit is better conditioned
    x = x - x.mean()
    lags = int(min(max_lag_s / dt_s, x.shape[1] // 2))
    acov = np.array([np.mean(x[:, :x.shape[1] - k] * x[:, k:]) for k in range(lags)])
    lag_s = np.arange(lags) * dt_s
    shape = (lambda s, tau: np.exp(-s / tau)) if order == 1 else (lambda s, tau: (1 + s / tau) * np.exp(-s / tau))
    (var, tau), _ = curve_fit(lambda s, v, tau: v * shape(s, tau), lag_s, acov,
                              p0=(max(acov[0], 1e-12), 2.0), bounds=([0.0, 1e-3], [np.inf, 1e3]))
    return float(np.sqrt(var)) * 1e-3, float(tau)


def window_sd(x: NDArray[np.float64], dt_s: float, window_s: float) -> float:
    """Median over back-to-back windows of the sd about each window's mean."""
    n = int(round(window_s / dt_s))
    sds = [x[i:i + n].std() for i in range(0, len(x) - n + 1, n)]
    return float(np.median(sds)) if sds else float("nan")


def describe(name: str, t_s: NDArray[np.float64], xyz: NDArray[np.float64]) -> None:
    """sd by window and the Gauss-Markov fits per axis of a series resampled at RESAMPLE_HZ."""
    dt = 1.0 / RESAMPLE_HZ
    grid = np.arange(t_s[0], t_s[-1], dt)
    print(f"{name}: {t_s[-1] - t_s[0]:.0f} s")
    for a, axis in enumerate(AXES):
        x = np.interp(grid, t_s, xyz[:, a])
        sds = ", ".join(f"{w:g} s {window_sd(x, dt, w) * 1e3:.2f}" for w in WINDOWS_S)
        fits = "; ".join(f"order {o} sigma {f[0] * 1e3:.2f} mm, tau {f[1]:.2f} s"
                         for o in (1, 2) for f in [gauss_markov_fit(x, dt, order=o)])
        print(f"  {axis}: sd by window (mm) {sds}; whole {x.std() * 1e3:.2f}; Gauss-Markov {fits}")


def hovers(te: NDArray[np.float64], d: NDArray[np.float64], starts: list[float], hover_s: float = 4.0) -> None:
    """Estimate - truth in the hover that ends in each settle: the ``hover_s`` before each take-off, pooled."""
    dt = 1.0 / RESAMPLE_HZ / 2
    grid = np.arange(-hover_s, 0.0, dt)
    segs = np.array([[np.interp(t0 + grid, te, d[:, a]) for a in range(3)] for t0 in starts])     # (k, 3, n)
    print(f"estimate - truth in the {hover_s:g} s before each take-off ({len(starts)} hovers, pooled):")
    for a, axis in enumerate(AXES):
        x = segs[:, a, :]
        fits = "; ".join(f"order {o} sigma {f[0] * 1e3:.2f} mm, tau {f[1]:.2f} s"
                         for o in (1, 2) for f in [gauss_markov_fit(x, dt, max_lag_s=hover_s / 2, order=o)])
        means = x.mean(axis=1).std() * 1e3
        print(f"  {axis}: sd {(x - x.mean()).std() * 1e3:.2f} mm (of the hovers' means {means:.2f});"
              f" 1 s window sd {np.median([window_sd(r, dt, 1.0) for r in x]) * 1e3:.2f} mm; Gauss-Markov {fits}")


def climb_starts(t_s: NDArray[np.float64], truth: NDArray[np.float64], climb_m: float = 10.0,
                 duration_s: float = 5.0, mark_m: float = 0.2) -> list[float]:
    """Take-off start times (vehicle s): each rise of the true height through ``mark_m`` above the hover,
    less the reference's time to that height (eq. 4.86's quintic)."""
    grid = np.linspace(0.0, duration_s, 5001)
    tau = float(np.interp(mark_m / climb_m, unit_quintic(grid, duration_s)[0], grid))
    up = -truth[:, 2]
    hover = np.median(up[up > 1.0])
    above = up > hover + mark_m
    rises = np.flatnonzero(above[1:] & ~above[:-1]) + 1
    return [float(t_s[i] - tau) for i in rises]


def per_iteration(te: NDArray[np.float64], d: NDArray[np.float64], starts: list[float],
                  duration_s: float = 5.0) -> None:
    """Estimate - truth over each take-off: at its start, its change within it (max - min) and the part that
    does not repeat (less the mean over take-offs 2..K, what the learner cannot learn), per axis, mm; then the
    Gauss-Markov fits of that part (the calibrated plant's wander, sitl_plant/wander.py)."""
    dt = 1.0 / RESAMPLE_HZ / 2
    grid = np.arange(0.0, duration_s, dt)
    runs = np.array([[np.interp(t0 + grid, te, d[:, a]) for a in range(3)] for t0 in starts])   # (k, 3, n)
    rest = runs - runs[1:].mean(axis=0)
    print("estimate - truth within each take-off (N, E, D mm): at t = 0; change (max - min); non-repeating max")
    for k, (r, nr) in enumerate(zip(runs, rest, strict=True), start=1):
        print(f"  {k:2d} (t0 {starts[k - 1]:6.1f} s): {', '.join(f'{v * 1e3:+6.1f}' for v in r[:, 0])}; "
              f"{', '.join(f'{v * 1e3:5.1f}' for v in np.ptp(r, axis=1))}; "
              f"{', '.join(f'{v * 1e3:5.1f}' for v in np.abs(nr).max(axis=1))}")
    print(f"its non-repeating part over take-offs 2-{len(starts)}:")
    for a, axis in enumerate(AXES):
        x = rest[1:, a, :]
        fits = "; ".join(f"order {o} sigma {f[0] * 1e3:.2f} mm, tau {f[1]:.2f} s"
                         for o in (1, 2) for f in [gauss_markov_fit(x, dt, max_lag_s=duration_s / 2, order=o)])
        one_s = np.median([r[i:i + int(1 / dt)].std() for r in x for i in range(0, len(r), int(1 / dt))])
        print(f"  {axis}: sd {x.std() * 1e3:.2f} mm (at t = 0 {x[:, 0].std() * 1e3:.2f}); 1 s window sd "
              f"{one_s * 1e3:.2f} mm; Gauss-Markov {fits}")


def iterations(store_root: Path) -> None:
    """Per stored iteration: max |e| per axis and e(0) (mm; x N, y E, z up)."""
    files = sorted(store_root.glob("**/iter/*"), key=lambda p: int(p.name))
    print("iteration: max |e| x, y, z (mm); e(0) x, y, z (mm)")
    for f in files:
        r = decode_record(f.read_bytes())
        e = [r.errors[k] for k in ("e_ux", "e_uy", "e_u1")]
        print(f"  {r.k:2d}: {', '.join(f'{np.abs(v).max() * 1e3:5.2f}' for v in e)}; "
              f"{', '.join(f'{v[0] * 1e3:+5.2f}' for v in e)}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tlog", type=Path, help="the ground station's tlog")
    p.add_argument("--bin", type=Path, help="ArduCopter's dataflash log of the same run")
    p.add_argument("--store-root", type=Path, help="the run's --store-root (iteration records)")
    p.add_argument("--rest-json", type=Path, help="scripts/rest_noise_windows.py --json output (at rest)")
    args = p.parse_args(argv)
    if args.store_root:
        iterations(args.store_root)
    if args.tlog and args.bin:
        te, est = estimate_from_tlog(args.tlog)
        tt, truth = truth_from_bin(args.bin)
        sel = (te >= tt[0]) & (te <= tt[-1])
        te, est = te[sel], est[sel]
        tru = np.c_[[np.interp(te, tt, truth[:, a]) for a in range(3)]].T
        d = est - tru
        a = np.c_[tru[:, 2], np.ones_like(te)]
        coef, *_ = np.linalg.lstsq(a, d[:, 2], rcond=None)
        print(f"estimate - truth, D: height scale {1 + coef[0]:.4f} fitted and removed")
        d[:, 2] -= a @ coef
        describe("estimate - truth (armed)", te, d)
        starts = climb_starts(tt, truth)
        hovers(te, d, starts)
        per_iteration(te, d, starts)
    if args.rest_json:
        rest = json.loads(args.rest_json.read_text())
        describe("estimate at rest", np.asarray(rest["t_s"]), np.asarray(rest["pos_ned_m"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
