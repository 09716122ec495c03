"""The compiled PTR step's own linear algebra against the reference's
(:mod:`torquemin.kernels._active_set`, ``min_norm_and_null_space`` and
``joint_jacobian_derivatives_into`` in :mod:`torquemin.kernels._numba_urdf`): the
active-set Newton method written as loops gives the reference's minimiser
(:func:`torquemin.kernels.scalar.active_set_newton`) on random problems with and
without active bounds; the QR gives the SVD's minimum-norm solution and null space;
the Jacobian derivatives formed from the Jacobian are Pinocchio's."""

import numpy as np
import pytest

from torquemin import kernels
from torquemin.kernels import scalar

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="needs numba")


def random_problem(rng, n, k, box):
    """A PTR-shaped problem: residual ``e(u) = e0 + E1 u + E2[u, u]`` (E2 symmetric
    in its last two indices), rows ``+-N scale u <= d`` of a box around ``tau0``
    (``box`` scales the box: small boxes make bounds active)."""
    e0 = rng.standard_normal(n)
    E1 = rng.standard_normal((n, k))
    E2 = rng.standard_normal((n, k, k)) * 0.3
    E2 = 0.5 * (E2 + E2.transpose(0, 2, 1))
    N = np.linalg.qr(rng.standard_normal((n, k)))[0]
    scale = 2.0
    C = np.vstack([N * scale, -N * scale])
    half = box * rng.uniform(0.5, 1.5, n)
    tau0 = rng.uniform(-half, half)
    if rng.random() < 0.3:  # start on a bound
        i = rng.integers(n)
        tau0[i] = half[i]
    d = np.concatenate([half - tau0, tau0 + half])
    return e0, E1, E2.reshape(n * k, k).copy(), C, d, np.zeros(k)


@pytest.mark.parametrize("n,k", [(7, 4), (7, 5), (6, 3), (7, 2)])
def test_loop_newton_equals_the_reference(rng, n, k):
    from torquemin.kernels._active_set import active_set_newton as loops

    reference = kernels.compiled().active_set_newton
    worked = fallbacks = active = 0
    for trial in range(150):
        box = [0.05, 0.3, 3.0][trial % 3]
        args = random_problem(rng, n, k, box)
        f_floor = 1e-300
        want, want_ok = reference(*args, f_floor, 100)
        got, got_ok, fallback = loops(*args, f_floor, 100)
        if fallback:
            fallbacks += 1
            continue
        worked += 1
        assert got_ok == want_ok
        assert np.abs(got - want).max() <= 1e-9 * max(1.0, np.abs(want).max())
        C, d = args[3], args[4]
        if np.any(C @ want >= d - 1e-9):
            active += 1
    assert fallbacks <= 3 and worked >= 140
    assert active >= 30  # the bounds mattered on many of them


def test_loop_newton_on_dependent_rows():
    """Two rows through the start point: exactly equal, the second is left out as the
    reference's rank test leaves it (the same minimiser); equal to round-off (1e-15),
    the QR cannot tell, and the loops leave the step to the reference."""
    from torquemin.kernels._active_set import active_set_newton as loops

    e0, E1 = np.array([1.0, 2.0, -1.0]), np.eye(3)[:, :2].copy()
    E2 = np.zeros((6, 2))
    d = np.array([0.0, 0.0, 5.0])
    C = np.array([[1.0, 1.0], [1.0, 1.0], [-1.0, 0.0]])
    u, ok, fallback = loops(e0, E1, E2, C, d, np.zeros(2), 1e-300, 100)
    want, want_ok = kernels.compiled().active_set_newton(e0, E1, E2, C, d, np.zeros(2),
                                                         1e-300, 100)
    assert not fallback and ok == want_ok
    np.testing.assert_allclose(u, want, atol=1e-14)
    C[1, 1] = 1.0 + 1e-15
    u, _, fallback = loops(e0, E1, E2, C, d, np.zeros(2), 1e-300, 100)
    assert fallback
    np.testing.assert_array_equal(u, np.zeros(2))


def test_pure_python_reference_is_what_numba_compiles(rng):
    """The reference the loops are compared with is the plain-Python function itself
    (compiled as it is): one problem through both."""
    args = random_problem(rng, 7, 4, 0.3)
    want, ok = scalar.active_set_newton(*args, 1e-300, 100)
    got, ok2 = kernels.compiled().active_set_newton(*args, 1e-300, 100)
    assert ok == ok2
    assert np.abs(got - want).max() <= 1e-12 * max(1.0, np.abs(want).max())


@pytest.mark.parametrize("m,n", [(3, 7), (2, 7), (3, 6), (2, 4)])
def test_min_norm_and_null_space_equal_the_svds(rng, m, n):
    solve = kernels.compiled_urdf().min_norm_and_null_space
    for _ in range(20):
        E = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-4, 2)
        r = rng.standard_normal(m)
        tau_p, N = solve(E, r)
        np.testing.assert_allclose(tau_p, np.linalg.lstsq(E, r, rcond=None)[0],
                                   rtol=1e-10, atol=1e-12 * np.abs(tau_p).max())
        assert N.shape == (n, n - m)
        np.testing.assert_allclose(N.T @ N, np.eye(n - m), atol=1e-13)
        assert np.abs(E @ N).max() <= 1e-13 * np.abs(E).max()


def test_min_norm_and_null_space_of_a_rank_deficient_map(rng):
    """A task Jacobian at a singularity (two equal rows): the SVD decides the rank, as
    in the reference (a one-dimensional row space leaves a null space of n - 1)."""
    solve = kernels.compiled_urdf().min_norm_and_null_space
    row = rng.standard_normal(7)
    E = np.vstack([row, row, 2 * row])
    r = np.array([1.0, 1.0, 2.0])
    tau_p, N = solve(E, r)
    assert N.shape == (7, 6)
    np.testing.assert_allclose(E @ tau_p, r, atol=1e-12)
    np.testing.assert_allclose(tau_p, np.linalg.pinv(E) @ r, atol=1e-12)


@pytest.mark.parametrize("scenario", ["panda_line", "ur5_line", "xarm7_line"])
def test_jacobian_derivatives_from_the_jacobian_are_pinocchios(scenario, rng):
    pin = pytest.importorskip("pinocchio")
    import torquemin as tm

    robot = tm.load_scenario(scenario).problem().robot
    model, data = robot._model, robot._data
    n = model.nv
    support = robot.joint_support
    assert support.shape == (n, n)
    form = kernels.compiled_urdf().joint_jacobian_derivatives_into
    for _ in range(3):
        q = robot.q0 + 0.5 * rng.standard_normal(n)
        pinocchios = np.empty((n, 6, n))
        for a in range(n):
            pin.computeCoriolisMatrix(model, data, q, np.eye(n)[a])
            pinocchios[a] = data.dJ
        ours = np.empty((n, 6, n))
        form(np.ascontiguousarray(data.J), support, ours)
        assert np.abs(ours - pinocchios).max() <= 1e-12 * max(1.0, np.abs(pinocchios).max())


def test_smallest_singular_value_bound(rng):
    """``1 / ||R^-1||_F`` is below the smallest singular value and within sqrt(r) of
    it (to round-off, eps times the largest), where the smallest diagonal entry can be
    far above it."""
    from torquemin.kernels._active_set import smallest_singular_value_bound

    for r in (1, 2, 3, 5):
        for _ in range(100):
            R = np.triu(rng.standard_normal((r, r)) * 10.0 ** rng.uniform(-4, 2, (r, r)))
            R = np.vstack([R, np.zeros((2, r))])  # (rows, cols) as the QR leaves it
            bound = smallest_singular_value_bound(R, r)
            sv = np.linalg.svd(R[:r], compute_uv=False)
            slack = 1e-13 * sv.max()  # round-off: eps times the condition number
            assert sv.min() / np.sqrt(r) - slack <= bound <= sv.min() + slack
    # nearly parallel rows of very different norms: diagonal 1e-8 and 1e-8, but the
    # smallest singular value 1e-16
    R = np.linalg.qr(np.array([[1e-8, 0.0], [1.0, 1e-8]]).T)[1]
    assert np.abs(np.diag(R)).min() > 1e-9
    assert smallest_singular_value_bound(np.ascontiguousarray(R), 2) < 1e-15


def test_rank_decisions_on_rows_of_very_different_norms():
    """Rows whose smallest singular value is far below every diagonal entry of their
    QR (a review's examples): the null space is the SVD's (rank 1, k = 3, the same
    minimum-norm solution), and the working-set test does not call such rows
    independent."""
    from torquemin.kernels._active_set import _independent

    solve = kernels.compiled_urdf().min_norm_and_null_space
    E = np.array([[1e-8, 0.0, 0.0, 0.0], [1.0, 1e-8, 0.0, 0.0]])
    r = np.array([1e-8, 1.0])
    tau_p, N = solve(E, r)
    assert N.shape == (4, 3)
    np.testing.assert_allclose(tau_p, np.linalg.pinv(E, rcond=4 * np.finfo(float).eps) @ r,
                               atol=1e-12)
    C = np.array([[1e-8, 0.0], [1.0, 1e-8]])
    work = [np.empty((2, 2)) for _ in range(3)]
    independent, certain = _independent(C, np.array([0, -1]), 1, 1, *work)
    assert np.linalg.matrix_rank(C) == 1
    assert not (independent and certain)
