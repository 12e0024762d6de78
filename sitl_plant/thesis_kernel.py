"""Compiled kernel of the thesis-exact model: eq. 4.75 with the listing's control laws inside.

One call flies one iteration: the feedback of eqs. 4.78-4.82 is evaluated continuously inside
a fixed-step RK4 (ERRATA item 9), the stored table row i is held over (t_{i-1}, t_i] (the
listing's one-sample look-ahead hold), and after the run the table is updated at the samples
as the listing does (items 8-12). Arrays are in thesis coordinates (Z up).

State x (12): X Y Z phi theta psi dX dY dZ dphi dtheta dpsi (eq. 4.74).
Table columns (8): u1 u2 u3 u4 ux uy dux duy (the listing's torque(:, 2:9)).
Desired columns (9): Xd Yd Zd dXd dYd dZd ddXd ddYd ddZd.
Constants (12): a1 a2 a3 a4 a5 a11 a22 a33 b/m g*m/b g b (a11 = l/Ix, ERRATA item 1).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

LIM_U = 0.95


@njit(cache=True)
def _clamp(v: float, lim: float) -> float:
    if v > lim:
        return lim
    if v < -lim:
        return -lim
    return v


@njit(cache=True)
def _outer(x, row, des, kp, kd, c, out):
    """u1, x/y accelerations and desired attitude (eqs. 4.79-4.82 as the listing evaluates them).

    out: [u1, ax, ay, phid, thd, phid_dot, thd_dot, ux, uy_clamped, dux, duy]
    """
    b_m = c[8]
    gm_b = c[9]
    u1 = row[0] + gm_b * (kp[2] * (des[2] - x[2]) + kd[2] * (des[5] - x[8]))
    ax = -math.sin(x[4]) * math.cos(x[3]) * b_m * u1
    ay = math.sin(x[3]) * b_m * u1
    ux = row[4] + kp[0] * (des[0] - x[0]) + kd[0] * (des[3] - x[6])
    uy = row[5] + kp[1] * (des[1] - x[1]) + kd[1] * (des[4] - x[7])
    dux = row[6] + kp[0] * (des[3] - x[6]) + kd[0] * (des[6] - ax)
    duy = row[7] + kp[1] * (des[4] - x[7]) + kd[1] * (des[7] - ay)
    uy = _clamp(uy, LIM_U)
    cx4 = math.cos(x[3])
    tx4 = math.tan(x[3])
    uxc = _clamp(ux / cx4, LIM_U)
    out[0] = u1
    out[1] = ax
    out[2] = ay
    out[3] = math.asin(uy)
    out[4] = -math.asin(uxc)
    out[5] = duy / math.sqrt(1.0 - uy * uy)
    out[6] = -(dux + tx4 * x[9] * ux) / (cx4 * math.sqrt(1.0 - uxc * uxc))
    out[7] = ux
    out[8] = uy
    out[9] = dux
    out[10] = duy


@njit(cache=True)
def _deriv(t, x, row, des, kp, kd, c, om_r, dist_mode, dist_level, work, dx):
    """Eq. 4.75 with the listing's feedback inside (ilc_QR_model)."""
    if dist_mode == 1:
        big_d = dist_level * (10.0 + 20.0 * math.sin(2.0 * math.pi * t))
        d1 = 0.1 * big_d
        d2 = big_d
        d3 = big_d
        d4 = 0.001 * big_d
    else:
        d1 = 0.0
        d2 = 0.0
        d3 = 0.0
        d4 = 0.0
    _outer(x, row, des, kp, kd, c, work)
    u1 = work[0]
    for j in range(6):
        dx[j] = x[j + 6]
    dx[6] = work[1]
    dx[7] = work[2]
    dx[8] = -d1 - c[10] + math.cos(x[4]) * math.cos(x[3]) * c[8] * u1
    dx[9] = -d2 + c[0] * x[10] * x[11] - c[1] * om_r * x[10] + c[5] * (
        row[1] + kp[3] * (work[3] - x[3]) + kd[3] * (work[5] - x[9]))
    dx[10] = -d3 + c[2] * x[9] * x[11] + c[3] * om_r * x[9] + c[6] * (
        row[2] + kp[4] * (work[4] - x[4]) + kd[4] * (work[6] - x[10]))
    dx[11] = -d4 + c[4] * x[9] * x[10] + c[7] * (row[3] + kp[5] * (0.0 - x[5]) + kd[5] * (0.0 - x[11]))


@njit(cache=True)
def thesis_iteration(x0, t_s, table, des_stage, des_sample, kp, kd, c, om_r, dist_mode, dist_level, n_sub,
                     x_out, table_out, omega_out):
    """Fly one iteration and compute the next table. Returns the rotor speed sum Omega_r of the
    last sample (ERRATA item 12: held for the whole next run).

    des_stage: (N-1, 2 n_sub + 1, 9) desired values at the RK4 stage times of each interval.
    """
    n = t_s.shape[0]
    x = x0.copy()
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    xt = np.empty(12)
    work = np.empty(11)
    x_out[0, :] = x
    for i in range(1, n):
        h = (t_s[i] - t_s[i - 1]) / n_sub
        row = table[i]
        for s in range(n_sub):
            t0 = t_s[i - 1] + s * h
            _deriv(t0, x, row, des_stage[i - 1, 2 * s], kp, kd, c, om_r, dist_mode, dist_level, work, k1)
            for j in range(12):
                xt[j] = x[j] + 0.5 * h * k1[j]
            _deriv(t0 + 0.5 * h, xt, row, des_stage[i - 1, 2 * s + 1], kp, kd, c, om_r, dist_mode, dist_level, work, k2)
            for j in range(12):
                xt[j] = x[j] + 0.5 * h * k2[j]
            _deriv(t0 + 0.5 * h, xt, row, des_stage[i - 1, 2 * s + 1], kp, kd, c, om_r, dist_mode, dist_level, work, k3)
            for j in range(12):
                xt[j] = x[j] + h * k3[j]
            _deriv(t0 + h, xt, row, des_stage[i - 1, 2 * s + 2], kp, kd, c, om_r, dist_mode, dist_level, work, k4)
            for j in range(12):
                x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        x_out[i, :] = x
    # Table update at the samples (listing A1, "CONTROL LAWS ASSIGNING").
    last_om_r = 0.0
    for i in range(n):
        xi = x_out[i]
        row = table[i]
        _outer(xi, row, des_sample[i], kp, kd, c, work)
        table_out[i, 0] = work[0]
        table_out[i, 1] = row[1] + kp[3] * (work[3] - xi[3]) + kd[3] * (work[5] - xi[9])
        table_out[i, 2] = row[2] + kp[4] * (work[4] - xi[4]) + kd[4] * (work[6] - xi[10])
        table_out[i, 3] = row[3] + kp[5] * (0.0 - xi[5]) + kd[5] * (0.0 - xi[11])
        table_out[i, 4] = work[7]          # ux, not clamped (item 11)
        table_out[i, 5] = work[8]          # uy, clamped
        table_out[i, 6] = work[9]
        table_out[i, 7] = work[10]
        # Om = sqrt(inv(C) u): the listing's rotor speeds (item 5), not a rotor-output model.
        u1 = table_out[i, 0]
        u2 = table_out[i, 1]
        u3 = table_out[i, 2]
        u4 = table_out[i, 3]
        w1 = 0.25 * u1 + 0.5 * u3 + 0.25 * u4
        w2 = 0.25 * u1 - 0.5 * u2 - 0.25 * u4
        w3 = 0.25 * u1 - 0.5 * u3 + 0.25 * u4
        w4 = 0.25 * u1 + 0.5 * u2 - 0.25 * u4
        o1 = math.sqrt(max(w1, 0.0))
        o2 = math.sqrt(max(w2, 0.0))
        o3 = math.sqrt(max(w3, 0.0))
        o4 = math.sqrt(max(w4, 0.0))
        omega_out[i, 0] = o1
        omega_out[i, 1] = o2
        omega_out[i, 2] = o3
        omega_out[i, 3] = o4
        last_om_r = o1 - o2 + o3 - o4
    return last_om_r


@njit(cache=True, parallel=True)
def thesis_batch(x0, t_s, table0, des_stage_list, des_sample, kp0, kd0, factors, c, dist_mode, dist_level, n_sub,
                 out_max):
    """Many gain configurations at once (prange over configurations), each flown for
    ``len(factors)`` iterations with gain factor s(k) = factors[k-1].

    kp0, kd0: (M, 6). n_sub: (M,) substeps per configuration; des_stage_list[j] the matching stage table.
    out_max: (M, K, 6) max |e_x|, |e_y|, |e_z| (m) and |phi|, |theta|, |psi| (rad).
    The listing's 5-digit table rounding is not applied here.
    """
    m = kp0.shape[0]
    n = t_s.shape[0]
    n_iter = factors.shape[0]
    for j in prange(m):
        table = table0.copy()
        table_out = np.empty_like(table0)
        x = np.empty((n, 12))
        omega = np.empty((n, 4))
        kp = np.empty(6)
        kd = np.empty(6)
        om_r = 0.0
        for it in range(n_iter):
            for q in range(6):
                kp[q] = factors[it] * kp0[j, q]
                kd[q] = factors[it] * kd0[j, q]
            om_r = thesis_iteration(x0, t_s, table, des_stage_list[j], des_sample, kp, kd, c, om_r, dist_mode,
                                    dist_level, np.int64(n_sub[j]), x, table_out, omega)
            table[:, :] = table_out
            for q in range(6):
                out_max[j, it, q] = 0.0
            for i in range(n):
                for q in range(3):
                    ep = abs(des_sample[i, q] - x[i, q])
                    if ep > out_max[j, it, q]:
                        out_max[j, it, q] = ep
                    ea = abs(x[i, 3 + q])
                    if ea > out_max[j, it, 3 + q]:
                        out_max[j, it, 3 + q] = ea
