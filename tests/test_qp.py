"""The QP shim (:mod:`torquemin.methods.qp`): the warm start and the screened solve give
the minimiser of the plain cold solve, through the compiled DAQP call and through the
Python wrapper alike."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("daqp")

from torquemin import kernels  # noqa: E402
from torquemin.methods.qp import EQUALITY, solve_qp, solve_qp_screened  # noqa: E402


def random_qp(rng, n=12, rows=40, equalities=2, feasible=True):
    F = rng.normal(size=(n, n))
    H = F.T @ F + 0.1 * np.eye(n)
    f = rng.normal(size=n) * 5.0
    C = rng.normal(size=(rows, n))
    centre = C @ rng.normal(size=n)
    lower = centre - rng.uniform(0.0, 1.0, size=rows)
    upper = centre + rng.uniform(0.0, 1.0, size=rows)
    lower[:equalities] = upper[:equalities] = centre[:equalities]
    if not feasible:  # two rows that exclude each other
        C[-1] = C[-2]
        lower[-1], upper[-1] = upper[-2] + 1.0, upper[-2] + 2.0
    sense = np.zeros(rows, dtype=np.intc)
    sense[:equalities] = EQUALITY
    return H, f, C, lower, upper, sense


@pytest.mark.parametrize("compiled", [True, False])
def test_warm_and_screened_solves_find_the_cold_minimiser(compiled, rng):
    if compiled and kernels.daqp_binding(1e-10) is None:
        pytest.skip("no compiled DAQP call (numba missing or an unchecked daqp)")
    solved = 0
    for _ in range(60):
        H, f, C, lower, upper, sense = random_qp(rng)
        if compiled:
            cold = solve_qp(H, f, C, lower, upper, sense)
        else:
            with kernels.reference_path():
                cold = solve_qp(H, f, C, lower, upper, sense)
        if not cold.optimal:
            continue
        solved += 1
        # the warm start from the solution of a nearby QP (bounds moved a little)
        nearby = solve_qp(H, f + 0.05 * rng.normal(size=f.size), C, lower, upper, sense)
        keep = rng.uniform(size=sense.size) < 0.3  # most rows left out at first
        for warm in (None, nearby.multipliers):
            context = kernels.reference_path() if not compiled else contextlib.nullcontext()
            with context:
                warmed = solve_qp(H, f, C, lower, upper, sense, warm)
                screened = solve_qp_screened(H, f, C, lower, upper, sense, keep, warm)
            for sol in (warmed, screened):
                assert sol.optimal
                np.testing.assert_allclose(sol.z, cold.z, rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(sol.multipliers, cold.multipliers, rtol=1e-7,
                                           atol=1e-7 * np.abs(cold.multipliers).max())
            # rows left out and never added carry no multiplier
            assert screened.multipliers.shape == sense.shape
    assert solved > 40


@pytest.mark.parametrize("compiled", [True, False])
def test_screened_solve_reports_an_infeasible_qp(compiled, rng):
    H, f, C, lower, upper, sense = random_qp(rng, feasible=False)
    keep = np.zeros(sense.size, dtype=bool)
    context = kernels.reference_path() if not compiled else contextlib.nullcontext()
    with context:
        assert solve_qp(H, f, C, lower, upper, sense).infeasible
        assert solve_qp_screened(H, f, C, lower, upper, sense, keep).infeasible


def test_the_factored_form_finds_the_same_minimiser_on_both_paths(rng):
    """``factored=True`` (LAPACK's Cholesky, DAQP on the least-distance problem) gives
    DAQP's own minimiser and multipliers, through the compiled call and the Python
    wrapper alike, and the two factored paths agree to rounding; an ``H`` LAPACK cannot
    factor goes to DAQP's own set-up (the same answer as without ``factored``)."""
    compiled = kernels.daqp_binding(1e-10) is not None
    solved = 0
    for size, rows in ((12, 40), (60, 150)):
        for _ in range(15):
            H, f, C, lower, upper, sense = random_qp(rng, n=size, rows=rows)
            with kernels.reference_path():
                plain = solve_qp(H, f, C, lower, upper, sense)
                reference = solve_qp(H, f, C, lower, upper, sense, factored=True)
            assert reference.exitflag == plain.exitflag
            if not plain.optimal:
                continue
            solved += 1
            scale = np.abs(plain.multipliers).max()
            others = [reference]
            if compiled:
                fast = solve_qp(H, f, C, lower, upper, sense, factored=True)
                assert fast.exitflag == plain.exitflag
                np.testing.assert_allclose(fast.z, reference.z, rtol=0,
                                           atol=1e-12 * np.abs(reference.z).max())
                others.append(fast)
            for sol in others:
                np.testing.assert_allclose(sol.z, plain.z, rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(sol.multipliers, plain.multipliers, rtol=1e-7,
                                           atol=1e-7 * scale)
    assert solved > 20
    H, f, C, lower, upper, sense = random_qp(rng)
    H[0, :] = H[:, 0] = 0.0  # positive semidefinite only: no Cholesky
    for context in ((kernels.reference_path(),) + ((contextlib.nullcontext(),)
                                                    if compiled else ())):
        with context:
            a = solve_qp(H, f, C, lower, upper, sense, factored=True)
            b = solve_qp(H, f, C, lower, upper, sense)
        assert a.exitflag == b.exitflag and np.array_equal(a.z, b.z)


def test_the_factored_path_is_the_one_in_use():
    """With the compiled DAQP call and SciPy's Cython BLAS and LAPACK, the binding carries
    their four addresses (an empty ``linalg`` would silently mean DAQP's own set-up)."""
    import importlib.util

    binding = kernels.daqp_binding(1e-10)
    if binding is None or importlib.util.find_spec("scipy.linalg.cython_blas") is None:
        pytest.skip("no compiled DAQP call or no SciPy Cython BLAS")
    assert binding.linalg.size == 4 and np.all(binding.linalg != 0)


@pytest.mark.parametrize("compiled", [True, False])
def test_later_screening_rounds_start_from_the_round_before(compiled, rng):
    """Where the first round breaks rows, the next starts from the last round's working
    set: over QPs that take two rounds or more, screened as ``mpc`` screens them (the
    warm start's active rows always in the first round), fewer DAQP iterations in all
    than rounds that each start from the warm start again (the replica below), and the
    same minimiser."""
    if compiled and kernels.daqp_binding(1e-10) is None:
        pytest.skip("no compiled DAQP call (numba missing or an unchecked daqp)")
    from torquemin.methods.qp import PRIMAL_TOL

    context = kernels.reference_path() if not compiled else contextlib.nullcontext()
    ours = replica = rounds_seen = 0
    with context:
        for _ in range(120):
            H, f, C, lower, upper, sense = random_qp(rng, n=20, rows=80)
            warm = solve_qp(H, f + rng.normal(size=f.size), C, lower, upper,
                            sense).multipliers
            # as mpc screens them: a few rows, and those active in the warm start
            keep = (rng.uniform(size=sense.size) < 0.15) | (warm != 0)
            sol = solve_qp_screened(H, f, C, lower, upper, sense, keep, warm)
            if not sol.optimal:
                continue
            kept, total, rounds = keep | (sense == EQUALITY), 0, 0
            while True:  # every round from ``warm`` (the way before)
                index = np.flatnonzero(kept)
                part = solve_qp(H, f, C[index], lower[index], upper[index], sense[index],
                                warm[index], factored=True)
                total, rounds = total + part.iterations, rounds + 1
                value = C @ part.z
                broken = ~kept & ((value > upper + PRIMAL_TOL) | (value < lower - PRIMAL_TOL))
                if not broken.any():
                    break
                kept |= broken
            np.testing.assert_allclose(sol.z, part.z, rtol=1e-9, atol=1e-9)
            if rounds >= 2:
                rounds_seen += 1
                ours, replica = ours + sol.iterations, replica + total
    assert rounds_seen >= 10 and ours < replica, (rounds_seen, ours, replica)


def kkt_residuals(H, f, C, lower, upper, sense, sol):
    """``(breach, stationarity, complementarity)`` of a solution and its multipliers
    (sign convention of :mod:`torquemin.methods.qp`): the largest breach of a row [its
    units]; ``H z + f + C^T lam`` over the size of its terms; and each multiplier times
    the distance of its row to the bound its sign names, over ``1 + |objective|``."""
    value = C @ sol.z
    breach = max(float(np.max(np.maximum(value - upper, lower - value))), 0.0)
    lam = sol.multipliers
    grad = H @ sol.z + f
    scale = np.abs(H) @ np.abs(sol.z) + np.abs(f) + np.abs(C.T) @ np.abs(lam) + 1.0
    stationarity = float(np.max(np.abs(grad + C.T @ lam) / scale))
    distance = np.where(lam > 0, upper - value, value - lower)
    distance[sense == EQUALITY] = 0.0
    objective = 0.5 * sol.z @ H @ sol.z + f @ sol.z
    complementarity = float(np.max(np.abs(lam) * np.abs(distance))) / (1.0 + abs(objective))
    return breach, stationarity, complementarity


def test_the_interior_point_solve_finds_daqps_minimiser(rng):
    pytest.importorskip("clarabel")
    from torquemin.methods.qp import solve_qp_interior

    solved = infeasible = 0
    for trial in range(40):
        H, f, C, lower, upper, sense = random_qp(rng, feasible=trial % 4 != 3)
        daqp_sol = solve_qp(H, f, C, lower, upper, sense)
        interior = solve_qp_interior(H, f, C, lower, upper, sense)
        assert interior.solver == "clarabel"
        assert interior.optimal == daqp_sol.optimal
        assert interior.infeasible == daqp_sol.infeasible
        if daqp_sol.optimal:
            solved += 1
            # (an interior point's accuracy: Clarabel's default tolerances, 1e-8 on the
            # duality gap)
            np.testing.assert_allclose(interior.z, daqp_sol.z, rtol=1e-4, atol=1e-4)
            # the same active set: the warm start it gives DAQP is the cold answer's
            assert np.array_equal(interior.multipliers != 0, daqp_sol.multipliers != 0)
            np.testing.assert_allclose(interior.multipliers, daqp_sol.multipliers,
                                       rtol=1e-3, atol=1e-3)
        else:
            infeasible += 1
    assert solved >= 20 and infeasible >= 8


def test_a_relaxed_qp_daqp_misjudges_is_solved_by_the_checked_solve():
    """A relaxed ``mpc`` QP (363 rows, 150 variables) captured on motion 106 of
    ``feasible_reach.toml`` with seed 20261230, at a step where the applied torque left
    the box: warm-started from the step before's multipliers, DAQP calls optimal a
    solution that breaks a row by 0.03. The checked solve returns Clarabel's minimiser,
    which keeps the rows and the optimality conditions. (Cold, DAQP calls the QP
    infeasible, which a linear program, HiGHS, shows it is not; Clarabel, asked, solves
    it; the checked solve takes DAQP's word on infeasibility, as documented.)"""
    pytest.importorskip("clarabel")
    from scipy.optimize import linprog

    from torquemin.methods.qp import CHECK_TOL, largest_breach, solve_qp_checked, \
        solve_qp_interior

    data = np.load(Path(__file__).parent / "data" / "relaxed_qp_daqp_misjudges.npz")
    H, f, C, lower, upper, sense, warm = (data[k] for k in
                                          ("H", "f", "C", "lower", "upper", "sense", "warm"))
    rows = np.vstack([C, -C])
    bounds = np.concatenate([upper, -lower])
    finite = np.abs(bounds) < 1e29
    lp = linprog(np.zeros(C.shape[1]), A_ub=rows[finite], b_ub=bounds[finite],
                 bounds=(None, None), method="highs")
    assert lp.status == 0  # the rows can all hold
    warmed = solve_qp(H, f, C, lower, upper, sense, warm)
    assert warmed.optimal and largest_breach(C, lower, upper, warmed.z) > 1e-2
    checked = solve_qp_checked(H, f, C, lower, upper, sense, warm)
    assert checked.optimal and checked.solver == "clarabel"
    interior = solve_qp_interior(H, f, C, lower, upper, sense)
    assert checked.iterations == warmed.iterations + interior.iterations  # both counted
    breach, stationarity, complementarity = kkt_residuals(H, f, C, lower, upper, sense,
                                                          checked)
    assert breach <= CHECK_TOL
    assert stationarity < 1e-6 and complementarity < 1e-8
    # DAQP's cold answer is "infeasible", and taken as said; Clarabel's is the same minimiser
    assert solve_qp(H, f, C, lower, upper, sense).infeasible
    assert solve_qp_checked(H, f, C, lower, upper, sense).infeasible
    np.testing.assert_allclose(interior.z, checked.z, rtol=1e-9, atol=1e-9)


def test_the_checked_solve_keeps_daqps_good_answers(rng):
    from torquemin.methods.qp import solve_qp_checked

    for _ in range(20):
        H, f, C, lower, upper, sense = random_qp(rng)
        plain = solve_qp(H, f, C, lower, upper, sense)
        checked = solve_qp_checked(H, f, C, lower, upper, sense)
        assert checked.solver == "daqp"
        assert np.array_equal(checked.z, plain.z) and checked.exitflag == plain.exitflag


def test_the_interior_point_solve_on_badly_scaled_costs(rng):
    """Feasible QPs whose cost has entries up to 1e6-1e10 (``mpc``'s relaxed QPs' slack
    weights reach such sizes): Clarabel on the unscaled cost stopped at its first
    iteration calling most of them infeasible; on the scaled cost it solves each (the
    optimality conditions hold), to DAQP's objective where DAQP solves it."""
    pytest.importorskip("clarabel")
    from torquemin.methods.qp import solve_qp_interior

    for cond in (1e6, 1e8, 1e10):  # (the fixture's relaxed QP: 4e6)
        for _ in range(8):
            _, f, C, lower, upper, sense = random_qp(rng, n=30, rows=80)
            Q, _ = np.linalg.qr(rng.normal(size=(30, 30)))
            H = Q @ np.diag(np.logspace(0, np.log10(cond), 30)) @ Q.T
            H = 0.5 * (H + H.T)
            lower, upper = 100.0 * lower, 100.0 * upper
            interior = solve_qp_interior(H, f, C, lower, upper, sense)
            assert interior.optimal, cond
            breach, stationarity, complementarity = kkt_residuals(H, f, C, lower, upper,
                                                                  sense, interior)
            # (breach in the rows' units: their bounds reach 100 here, and Clarabel's
            # tolerance is relative, 1e-8)
            assert breach < 1e-8 * (1.0 + np.abs(np.r_[lower, upper]).max())
            assert stationarity < 1e-6 and complementarity < 1e-8
            # where DAQP solves it too, the objectives agree (the minimiser itself is
            # ill-determined along H's weak directions at these conditions)
            daqp_sol = solve_qp(H, f, C, lower, upper, sense)
            if daqp_sol.optimal:
                def cost(z):
                    return 0.5 * z @ H @ z + f @ z
                assert (abs(cost(interior.z) - cost(daqp_sol.z))
                        <= 1e-6 * abs(cost(daqp_sol.z)))


def test_the_checked_solve_returns_no_optimum_where_neither_answer_holds(monkeypatch, rng):
    """Where DAQP's optimum breaks a row and Clarabel's does too (or Clarabel ends
    neither solved nor infeasible), the checked solve says "not optimal" (exit flag 0,
    both solvers' iterations), so that its caller tries its next formulation."""
    from dataclasses import replace

    import torquemin.methods.qp as qp

    H, f, C, lower, upper, sense = random_qp(rng)
    good = qp.solve_qp(H, f, C, lower, upper, sense)
    assert good.optimal
    broken = replace(good, z=good.z + 1.0)  # breaks rows by far more than CHECK_TOL
    assert qp.largest_breach(C, lower, upper, broken.z) > 1e-3
    monkeypatch.setattr(qp, "solve_qp", lambda *args, **kwargs: broken)
    for second in (replace(broken, solver="clarabel", iterations=7),
                   replace(good, exitflag=0, solver="clarabel", iterations=7)):
        monkeypatch.setattr(qp, "solve_qp_interior", lambda *args, s=second: s)
        sol = qp.solve_qp_checked(H, f, C, lower, upper, sense)
        assert not sol.optimal and not sol.infeasible
        assert sol.iterations == broken.iterations + 7
    # and where Clarabel's answer holds, it is taken
    monkeypatch.setattr(qp, "solve_qp_interior",
                        lambda *args: replace(good, solver="clarabel", iterations=7))
    assert qp.solve_qp_checked(H, f, C, lower, upper, sense).solver == "clarabel"
