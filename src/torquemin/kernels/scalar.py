"""The small solvers of the exact PTR, written once in plain Python (and numpy) that
numba also compiles (:mod:`torquemin._kernels_numba` wraps these very functions), so the
reference and the compiled path share one implementation. Self-contained on purpose:
no calls to other Python functions, arrays in, floats out.
"""

from __future__ import annotations

import math

import numpy as np

EPS = 2.220446049250313e-16  # float64 machine epsilon


def minimise_on_interval(c):
    """The global minimiser on ``[-1, 1]`` of the quartic ``c[0] + c[1] u + ... +
    c[4] u^4`` (``c[4] >= 0`` or not: any quartic).

    The derivative is monotone between consecutive roots of the (quadratic) second
    derivative; on every such piece where it goes from negative to positive it has one
    root, a local minimum, found by safeguarded Newton steps (bisection when Newton
    leaves the bracket) to machine precision. The minimum is the best of those roots
    and the two ends."""
    c0, c1, c2, c3, c4 = c[0], c[1], c[2], c[3], c[4]
    d0, d1, d2, d3 = c1, 2.0 * c2, 3.0 * c3, 4.0 * c4  # f'
    e0, e1, e2 = 2.0 * c2, 6.0 * c3, 12.0 * c4  # f''
    # roots of f'' (stable quadratic formula; e2 may vanish), kept inside (-1, 1)
    r1, r2 = 2.0, 2.0  # "none"
    big = max(abs(e2), abs(e1), abs(e0))
    if big > 0.0:
        if abs(e2) <= 1e-14 * big:
            if e1 != 0.0:
                r1 = -e0 / e1
        else:
            disc = e1 * e1 - 4.0 * e2 * e0
            if disc >= 0.0:
                sq = math.sqrt(disc)
                t = -0.5 * (e1 + (sq if e1 >= 0.0 else -sq))
                r1 = t / e2
                if t != 0.0:
                    r2 = e0 / t
    if not -1.0 < r1 < 1.0:
        r1 = 2.0
    if not -1.0 < r2 < 1.0:
        r2 = 2.0
    if r2 < r1:
        r1, r2 = r2, r1
    best_u = -1.0
    best_f = (((c4 * -1.0 + c3) * -1.0 + c2) * -1.0 + c1) * -1.0 + c0
    f_one = c4 + c3 + c2 + c1 + c0
    if f_one < best_f:
        best_u, best_f = 1.0, f_one
    for piece in range(3):
        a = -1.0 if piece == 0 else (r1 if piece == 1 else r2)
        b = r1 if piece == 0 else (r2 if piece == 1 else 1.0)
        if a >= 2.0:
            break
        if b >= 2.0:
            b = 1.0
        da = ((d3 * a + d2) * a + d1) * a + d0
        db = ((d3 * b + d2) * b + d1) * b + d0
        if da < 0.0 < db:
            lo, hi = a, b
            u = 0.5 * (a + b)
            for _ in range(100):
                fu = ((d3 * u + d2) * u + d1) * u + d0
                if fu == 0.0:
                    break
                if fu < 0.0:
                    lo = u
                else:
                    hi = u
                slope = (e2 * u + e1) * u + e0
                step = u - fu / slope if slope > 0.0 else 0.5 * (lo + hi)
                if not lo < step < hi:
                    step = 0.5 * (lo + hi)
                tol = 4.0 * EPS * max(1.0, abs(u))
                done = abs(step - u) <= tol or hi - lo <= tol
                u = step
                if done:
                    break
        elif da == 0.0 and db > 0.0:
            u = a
        else:
            continue
        fu = (((c4 * u + c3) * u + c2) * u + c1) * u + c0
        if fu < best_f:
            best_u, best_f = u, fu
        if b == 1.0:
            break
    return best_u


def least_violation_on_line(tau_p, direction, lower, upper):
    """``min_z max_i |tau_p + d z - mid|_i / half_i``: the smallest uniform scaling of
    the torque box about its centre that meets the line ``tau_p + d z`` [N m]. The
    violation is convex and piecewise linear in ``z``; its minimum is at one of its
    breakpoints (a zero of one term, or where two terms cross), all of which are tried.
    Returns ``(z, scaling)``."""
    n = tau_p.size
    a = [0.0] * n
    b = [0.0] * n
    bmax = 0.0
    for i in range(n):
        mid, half = 0.5 * (upper[i] + lower[i]), 0.5 * (upper[i] - lower[i])
        a[i] = (tau_p[i] - mid) / half
        b[i] = direction[i] / half
        bmax = max(bmax, abs(b[i]))
    moving = [abs(b[i]) > 1e-14 * max(bmax, 1e-300) for i in range(n)]
    best_z, best_v = 0.0, math.inf
    if bmax == 0.0:  # the line does not move: every z is as good
        worst = 0.0
        for i in range(n):
            worst = max(worst, abs(a[i]))
        return 0.0, worst
    for i in range(n):
        if not moving[i]:
            continue
        for j in range(-1, n):
            for sign in (1.0, -1.0):
                if j == -1:
                    if sign < 0.0:
                        continue
                    z = -a[i] / b[i]
                else:
                    if not moving[j]:
                        continue
                    den = b[i] - sign * b[j]
                    if den == 0.0:
                        continue
                    z = (sign * a[j] - a[i]) / den
                if not math.isfinite(z):
                    continue
                violation = 0.0
                for k in range(n):
                    violation = max(violation, abs(a[k] + b[k] * z))
                if violation < best_v:
                    best_z, best_v = z, violation
    return best_z, best_v


def active_set_newton(e0, E1, E2, C, d, u_start, f_floor, max_iterations):
    """Minimise ``0.5 ||e(u)||^2``, ``e(u) = e0 + E1 u + E2[u, u]``, subject to
    ``C u <= d`` from the feasible ``u_start``: the primal active-set Newton method of
    :func:`torquemin.methods.ptr_exact.minimise_on_polytope` (which documents it).
    ``E2`` is given as the (n k, k) array ``E2.reshape(n * k, k)``; ``f_floor`` is the
    objective's round-off floor. Returns ``(u, converged)``."""
    n, k, rows = e0.shape[0], u_start.shape[0], C.shape[0]
    u = u_start.copy()
    row_norm = np.sqrt((C * C).sum(axis=1))
    tol_c = 1e-12 * np.maximum(1.0, np.abs(d))
    working = np.full(rows, -1)  # the working set's rows: working[:nw]
    nw = 0
    slack = d - C @ u
    for i in range(rows):
        if nw < k and slack[i] <= tol_c[i]:
            trial = np.empty((nw + 1, k))
            for r in range(nw):
                trial[r] = C[working[r]]
            trial[nw] = C[i]
            if np.linalg.matrix_rank(trial) == nw + 1:
                working[nw] = i
                nw += 1
    E2_rows = E2.reshape(n, k * k)
    Eu = (E2 @ u).reshape(n, k)
    e = e0 + E1 @ u + Eu @ u
    f = 0.5 * (e @ e)
    for _ in range(max_iterations):
        Je = E1 + 2.0 * Eu
        g = Je.T @ e
        H = Je.T @ Je + 2.0 * (e @ E2_rows).reshape(k, k)
        if nw > 0:
            Cw = np.empty((nw, k))
            for r in range(nw):
                Cw[r] = C[working[r]]
            _, sv, vt = np.linalg.svd(Cw)
            tol = max(nw, k) * EPS * sv.max()
            rank = 0
            for s in sv:
                if s > tol:
                    rank += 1
            Z = vt[rank:].T.copy()
        else:
            Cw = np.zeros((0, k))
            Z = np.eye(k)
        p = np.zeros(k)
        if Z.shape[1] > 0:
            gz = Z.T @ g
            w, V = np.linalg.eigh(Z.T @ H @ Z)
            w = np.maximum(w, max(1e-12 * np.abs(w).max(), 1e-300))
            p = -(Z @ (V @ ((V.T @ gz) / w)))
        # stationary on the working set when the predicted decrease is round-off of f
        if -(g @ p) <= 1e-14 * f + f_floor:
            if nw == 0:
                return u, True
            lam = np.linalg.lstsq(Cw.T, -g)[0]
            norm_min = math.inf
            for r in range(nw):
                norm_min = min(norm_min, row_norm[working[r]])
            tol = 1e-9 * np.sqrt(g @ g) / norm_min + 1e-300
            drop = 0
            for r in range(nw):
                if lam[r] < lam[drop]:
                    drop = r
            if lam[drop] >= -tol:
                return u, True
            for r in range(drop, nw - 1):
                working[r] = working[r + 1]
            nw -= 1
            working[nw] = -1
            continue
        Cp = C @ p
        slack = d - C @ u
        p_norm = np.sqrt(p @ p)
        alpha_max, blocking = 1.0, -1
        for i in range(rows):
            if Cp[i] <= 1e-15 * row_norm[i] * p_norm:
                continue
            in_working = False
            for r in range(nw):
                if working[r] == i:
                    in_working = True
            if in_working:
                continue
            a = max(slack[i], 0.0) / Cp[i]
            if a < alpha_max:
                alpha_max, blocking = a, i
        alpha, slope = alpha_max, g @ p
        accepted = False
        for _ in range(60):
            u_new = u + alpha * p
            Eu_new = (E2 @ u_new).reshape(n, k)
            e_new = e0 + E1 @ u_new + Eu_new @ u_new
            f_new = 0.5 * (e_new @ e_new)
            if f_new <= f + 1e-4 * alpha * slope:
                accepted = True
                break
            alpha *= 0.5
            blocking = -1
        if not accepted:
            return u, f <= 1e3 * f_floor  # no decrease left: converged only at the floor
        u, f, e, Eu = u_new, f_new, e_new, Eu_new
        if blocking >= 0:
            working[nw] = blocking
            nw += 1
    return u, False
