"""The exact PTR's active-set Newton method written out as loops (numba), for the
compiled PTR step on URDF robots (:func:`torquemin.kernels._numba_urdf.ptr_step`).

:func:`active_set_newton` computes what
:func:`torquemin.kernels.scalar.active_set_newton` computes (the reference, written in
numpy and compiled as it is for the reference path), with the same iterates and the
same decisions, but without a BLAS or LAPACK call: the problems are tiny (``k`` <= 6
unknowns, ``2 n`` rows), where each of the reference's ``@``, ``svd``, ``eigh`` and
``lstsq`` costs more in its call than in its arithmetic. On the 1,001 solves of a
``panda_line`` run (k = 4, 3-16 iterations), called from Python in turn with the
reference: 6.6 us against 33.5 us per solve at the median (docs/speed.md).

The linear algebra that differs, and why the iterates are the same to round-off:

- the working set's null space ``Z`` comes from a Householder QR of its rows (the
  reference: an SVD). Both are orthonormal bases of the same space, and the Newton step
  ``-Z (Z^T H Z)_+^-1 Z^T g`` (the reduced Hessian with its eigenvalues clipped) does
  not depend on which orthonormal basis;
- the reduced Hessian's eigenvalues come from cyclic Jacobi rotations (to machine
  precision) instead of LAPACK's ``syevd``, and only where some may be clipped: where
  none can be (:func:`_well_conditioned_solve` proves it), the step is a Cholesky
  solve, which is what the clipped eigen-solve then equals;
- the multipliers solve ``Cw^T lam = -g`` by the same QR, which is the least-squares
  solution the reference's ``lstsq`` gives when the working rows are independent.

Where the QR cannot prove the working rows independent (a lower bound on ``R``'s
smallest singular value, :func:`smallest_singular_value_bound`, above 1e3 times the
reference's SVD rank tolerance), the solve is left to the reference (``fallback`` is
returned), so degenerate working sets keep the reference's rank decisions.
tests/test_ptr_active_set.py compares the two on random problems;
tests/test_ptr_urdf_kernel.py the whole step on random states and in closed loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torquemin.kernels._numba import chol_solve_into, cholesky
from torquemin.kernels.scalar import EPS


@njit(cache=True)
def _residual_into(e0, E1, E2, u, Eu, e):
    """``Eu = E2[u]`` (n, k) and ``e = e0 + E1 u + Eu u`` (n); returns the objective
    ``0.5 ||e||^2``."""
    n, k = E1.shape
    f = 0.0
    for a in range(n):
        acc = e0[a]
        for i in range(k):
            s = 0.0
            for j in range(k):
                s += E2[a * k + i, j] * u[j]
            Eu[a, i] = s
            acc += (E1[a, i] + s) * u[i]
        e[a] = acc
        f += acc * acc
    return 0.5 * f


@njit(cache=True)
def householder_qr(A, rows, cols, Q, R):
    """Householder QR of ``A[:rows, :cols]`` (rows >= cols): ``Q`` (rows, rows)
    orthogonal, ``R`` (rows, cols) upper triangular, ``A = Q R``. Returns nothing."""
    for i in range(rows):
        for j in range(cols):
            R[i, j] = A[i, j]
        for j in range(rows):
            Q[i, j] = 1.0 if i == j else 0.0
    v = np.empty(rows)
    for c in range(cols):
        norm = 0.0
        for i in range(c, rows):
            norm += R[i, c] * R[i, c]
        norm = math.sqrt(norm)
        if norm == 0.0:
            continue
        alpha = -norm if R[c, c] >= 0.0 else norm
        vnorm = 0.0
        for i in range(c, rows):
            v[i] = R[i, c]
        v[c] -= alpha
        for i in range(c, rows):
            vnorm += v[i] * v[i]
        if vnorm == 0.0:
            continue
        # R <- (I - 2 v v^T / v^T v) R, Q <- Q (I - 2 v v^T / v^T v)
        for j in range(c, cols):
            s = 0.0
            for i in range(c, rows):
                s += v[i] * R[i, j]
            s *= 2.0 / vnorm
            for i in range(c, rows):
                R[i, j] -= s * v[i]
        for i in range(rows):
            s = 0.0
            for j in range(c, rows):
                s += Q[i, j] * v[j]
            s *= 2.0 / vnorm
            for j in range(c, rows):
                Q[i, j] -= s * v[j]


@njit(cache=True)
def smallest_singular_value_bound(R, r):
    """A lower bound on the smallest singular value of the upper triangular
    ``R[:r, :r]``: ``1 / ||R^-1||_F`` (0 where a diagonal entry is zero). Unlike the
    smallest diagonal entry, which only bounds it from above, this can prove a rank:
    rows of very different norms that are nearly parallel give a large diagonal and
    a tiny singular value."""
    inv_frob = 0.0
    y = np.empty(r)
    for c in range(r):  # column c of R^-1, from the bottom up
        for i in range(r - 1, -1, -1):
            if i > c:
                y[i] = 0.0
                continue
            v = 1.0 if i == c else 0.0
            for j in range(i + 1, c + 1):
                v -= R[i, j] * y[j]
            if R[i, i] == 0.0:
                return 0.0
            y[i] = v / R[i, i]
            inv_frob += y[i] * y[i]
    return 1.0 / math.sqrt(inv_frob) if inv_frob > 0.0 else math.inf


@njit(cache=True)
def _jacobi_eigh(A, k, w, V):
    """Eigenvalues ``w`` and orthonormal eigenvectors ``V`` (columns) of the symmetric
    ``A[:k, :k]`` by cyclic Jacobi rotations (``A`` is overwritten)."""
    for i in range(k):
        for j in range(k):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(100):
        off = 0.0
        diag = 0.0
        for i in range(k):
            diag += A[i, i] * A[i, i]
            for j in range(i + 1, k):
                off += A[i, j] * A[i, j]
        if off <= (EPS * EPS) * diag or off == 0.0:
            break
        for p in range(k - 1):
            for q in range(p + 1, k):
                apq = A[p, q]
                if abs(apq) <= 1e-300:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for r in range(k):  # A <- A G (columns p, q)
                    arp, arq = A[r, p], A[r, q]
                    A[r, p] = c * arp - s * arq
                    A[r, q] = s * arp + c * arq
                for r in range(k):  # A <- G^T A (rows p, q)
                    apr, aqr = A[p, r], A[q, r]
                    A[p, r] = c * apr - s * aqr
                    A[q, r] = s * apr + c * aqr
                A[p, q] = 0.0
                A[q, p] = 0.0
                for r in range(k):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p] = c * vrp - s * vrq
                    V[r, q] = s * vrp + c * vrq
    for i in range(k):
        w[i] = A[i, i]


@njit(cache=True)
def _well_conditioned_solve(A, b, y):
    """``y = A^-1 b`` for the symmetric ``A`` by Cholesky where that provably equals
    the reference's clipped eigen-solve, i.e. where every eigenvalue exceeds the
    clipping floor ``1e-12`` times the largest with room to spare: the smallest is at
    least ``sigma^2``, ``sigma`` the lower bound on the smallest singular value of
    ``L^T`` (:func:`smallest_singular_value_bound`, ``A = L L^T``), and the largest at
    most the largest absolute row sum. Returns False (``y`` undefined) otherwise."""
    k = A.shape[0]
    L, ok = cholesky(A)
    if not ok:
        return False
    sigma = smallest_singular_value_bound(L.T, k)
    row_max = 0.0
    for i in range(k):
        s = 0.0
        for j in range(k):
            s += abs(A[i, j])
        row_max = max(row_max, s)
    if not sigma * sigma > 1e-10 * row_max:
        return False
    y[:k] = b[:k]
    chol_solve_into(L, y[:k])
    return True


@njit(cache=True)
def _rows_qr(C, working, nw, extra, A, Q, R):
    """The Householder QR ``Q R`` of the working rows ``C[working[:nw]]`` (then row
    ``extra`` where it is >= 0) as the columns of ``A``, and the reference's SVD rank
    tolerance for them (``max(rows, k) eps`` times their Frobenius norm, which bounds
    the largest singular value). Returns ``(rows, tolerance)``."""
    k = C.shape[1]
    rows = nw + 1 if extra >= 0 else nw
    frob = 0.0
    for r in range(rows):
        row = working[r] if r < nw else extra
        for j in range(k):
            A[j, r] = C[row, j]
            frob += C[row, j] * C[row, j]
    householder_qr(A, k, rows, Q, R)
    return rows, max(rows, k) * EPS * math.sqrt(frob)


@njit(cache=True)
def _independent(C, working, nw, i, Q, R, A):
    """Whether row ``i`` of ``C`` is independent of the working rows, as the
    reference's ``matrix_rank`` of the stacked rows decides (its SVD tolerance, with
    the largest singular value bounded by the Frobenius norm). Returns
    ``(independent, certain)``: independent for certain where the smallest singular
    value provably exceeds 1e3 times that tolerance
    (:func:`smallest_singular_value_bound`), dependent for certain where a diagonal
    entry of ``R`` (an upper bound on it) is below 1e-3 times it."""
    rows, tol = _rows_qr(C, working, nw, i, A, Q, R)
    if smallest_singular_value_bound(R, rows) > 1e3 * tol:
        return True, True
    for r in range(rows):
        if abs(R[r, r]) < 1e-3 * tol:
            return False, True
    return False, False


@njit(cache=True)
def active_set_newton(e0, E1, E2, C, d, u_start, f_floor, max_iterations):
    """:func:`torquemin.kernels.scalar.active_set_newton` (same arguments) as loops.
    Returns ``(u, converged, fallback)``: with ``fallback`` set the working set became
    dependent to round-off and the caller runs the reference from ``u_start``
    instead."""
    n, k, rows = e0.shape[0], u_start.shape[0], C.shape[0]
    u = u_start.copy()
    row_norm = np.empty(rows)
    for i in range(rows):
        s = 0.0
        for j in range(k):
            s += C[i, j] * C[i, j]
        row_norm[i] = math.sqrt(s)
    working = np.full(rows, -1)
    nw = 0
    A = np.empty((k, k))
    Q = np.empty((k, k))
    R = np.empty((k, k))
    for i in range(rows):
        if nw >= k:
            continue
        s = d[i]
        for j in range(k):
            s -= C[i, j] * u[j]
        if s <= 1e-12 * max(1.0, abs(d[i])):
            independent, certain = _independent(C, working, nw, i, Q, R, A)
            if not certain:
                return u, False, True
            if independent:
                working[nw] = i
                nw += 1
    Eu = np.empty((n, k))
    e = np.empty(n)
    Eu_new = np.empty((n, k))
    e_new = np.empty(n)
    u_new = np.empty(k)
    f = _residual_into(e0, E1, E2, u, Eu, e)
    g = np.empty(k)
    H = np.empty((k, k))
    Hz = np.empty((k, k))
    Vz = np.empty((k, k))
    w = np.empty(k)
    gz = np.empty(k)
    y = np.empty(k)
    p = np.empty(k)
    lam = np.empty(k)
    for _ in range(max_iterations):
        # gradient and Hessian of 0.5 ||e||^2: Je = E1 + 2 Eu
        for i in range(k):
            s = 0.0
            for a in range(n):
                s += (E1[a, i] + 2.0 * Eu[a, i]) * e[a]
            g[i] = s
        for i in range(k):
            for j in range(i, k):
                s = 0.0
                for a in range(n):
                    s += ((E1[a, i] + 2.0 * Eu[a, i]) * (E1[a, j] + 2.0 * Eu[a, j])
                          + e[a] * (E2[a * k + i, j] + E2[a * k + j, i]))
                H[i, j] = s
                H[j, i] = s
        # the working set's null space: the last k - nw columns of Q, Cw^T = Q R
        if nw > 0:
            _, tol = _rows_qr(C, working, nw, -1, A, Q, R)
            if not smallest_singular_value_bound(R, nw) > 1e3 * tol:
                return u_start.copy(), False, True
        else:
            for i in range(k):
                for j in range(k):
                    Q[i, j] = 1.0 if i == j else 0.0
        kz = k - nw
        for i in range(k):
            p[i] = 0.0
        if kz > 0:
            for a in range(kz):
                s = 0.0
                for i in range(k):
                    s += Q[i, nw + a] * g[i]
                gz[a] = s
                for b in range(kz):
                    s = 0.0
                    for i in range(k):
                        hi = 0.0
                        for j in range(k):
                            hi += H[i, j] * Q[j, nw + b]
                        s += Q[i, nw + a] * hi
                    Hz[a, b] = s
            for a in range(kz):  # symmetric to round-off; make it exactly so
                for b in range(a + 1, kz):
                    avg = 0.5 * (Hz[a, b] + Hz[b, a])
                    Hz[a, b] = avg
                    Hz[b, a] = avg
            # y = Hz^-1 gz by Cholesky where no eigenvalue would be clipped, else as the
            # reference: the eigenvalues clipped at 1e-12 times the largest
            if not _well_conditioned_solve(Hz[:kz, :kz], gz, y):
                _jacobi_eigh(Hz, kz, w, Vz)
                wmax = 0.0
                for a in range(kz):
                    wmax = max(wmax, abs(w[a]))
                floor = max(1e-12 * wmax, 1e-300)
                for a in range(kz):
                    s = 0.0
                    for b in range(kz):
                        s += Vz[b, a] * gz[b]
                    lam[a] = s / max(w[a], floor)
                for a in range(kz):
                    s = 0.0
                    for b in range(kz):
                        s += Vz[a, b] * lam[b]
                    y[a] = s
            for i in range(k):
                s = 0.0
                for a in range(kz):
                    s += Q[i, nw + a] * y[a]
                p[i] = -s
        gp = 0.0
        for i in range(k):
            gp += g[i] * p[i]
        if -gp <= 1e-14 * f + f_floor:
            if nw == 0:
                return u, True, False
            # multipliers: Cw^T lam = -g, Cw^T = Q[:, :nw] R[:nw]
            for r in range(nw):
                s = 0.0
                for i in range(k):
                    s -= Q[i, r] * g[i]
                lam[r] = s
            for r in range(nw - 1, -1, -1):
                s = lam[r]
                for c in range(r + 1, nw):
                    s -= R[r, c] * lam[c]
                lam[r] = s / R[r, r]
            norm_min = math.inf
            for r in range(nw):
                norm_min = min(norm_min, row_norm[working[r]])
            gg = 0.0
            for i in range(k):
                gg += g[i] * g[i]
            tol = 1e-9 * math.sqrt(gg) / norm_min + 1e-300
            drop = 0
            for r in range(nw):
                if lam[r] < lam[drop]:
                    drop = r
            if lam[drop] >= -tol:
                return u, True, False
            for r in range(drop, nw - 1):
                working[r] = working[r + 1]
            nw -= 1
            working[nw] = -1
            continue
        p_norm = 0.0
        for i in range(k):
            p_norm += p[i] * p[i]
        p_norm = math.sqrt(p_norm)
        alpha_max, blocking = 1.0, -1
        for i in range(rows):
            cp = 0.0
            cu = 0.0
            for j in range(k):
                cp += C[i, j] * p[j]
                cu += C[i, j] * u[j]
            if cp <= 1e-15 * row_norm[i] * p_norm:
                continue
            in_working = False
            for r in range(nw):
                if working[r] == i:
                    in_working = True
            if in_working:
                continue
            a = max(d[i] - cu, 0.0) / cp
            if a < alpha_max:
                alpha_max, blocking = a, i
        alpha = alpha_max
        accepted = False
        f_new = f
        for _ in range(60):
            for i in range(k):
                u_new[i] = u[i] + alpha * p[i]
            f_new = _residual_into(e0, E1, E2, u_new, Eu_new, e_new)
            if f_new <= f + 1e-4 * alpha * gp:
                accepted = True
                break
            alpha *= 0.5
            blocking = -1
        if not accepted:
            return u, f <= 1e3 * f_floor, False
        u[:] = u_new
        e[:] = e_new
        Eu[:, :] = Eu_new
        f = f_new
        if blocking >= 0:
            working[nw] = blocking
            nw += 1
    return u, False, False
