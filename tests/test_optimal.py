"""The whole-motion optimum (issue 5, section 2): dynamics written once, IPOPT status,
constraint violation, lower bound on the local methods, feasibility margin.

The IPOPT solves are shared: one :class:`OptimalSolver` per scenario for the session
(its transcription is built once and each variant is solved once).
"""

import numpy as np
import pytest

import torquemin as tm
from torquemin.errors import UserInputError
from torquemin.robots import planar_expr as expr
from torquemin.robots.planar import PlanarArm, report_arm

casadi = pytest.importorskip("casadi")

from torquemin import optimal  # noqa: E402

pytestmark = pytest.mark.slow


def test_planar_expr_matches_snapshot(rng):
    arms = [report_arm(),
            PlanarArm(link_lengths=[1.0, 0.7, 0.5, 0.3], link_masses=[4.0, 3.0, 2.0, 1.0],
                      torque_limits=np.ones(4), q0=np.zeros(4), gravity=[0.5, -9.81],
                      link_com=[0.3, 0.4, 0.1, 0.2], link_inertia=[0.2, 0.1, 0.05, 0.01])]
    for arm in arms:
        n = arm.n_joints
        q_sym, qd_sym, qdd_sym = (casadi.SX.sym(s, n) for s in ("q", "qd", "qdd"))
        ops = expr.casadi_ops()
        tau_fn = casadi.Function("tau", [q_sym, qd_sym, qdd_sym],
                                 [casadi.vertcat(*expr.inverse_dynamics(arm, q_sym, qd_sym,
                                                                        qdd_sym, ops))])
        x_fn = casadi.Function("x", [q_sym], [casadi.vertcat(*expr.task_position(arm, q_sym, ops))])
        for _ in range(5):
            q, qd, qdd = rng.uniform(-3, 3, size=(3, n))
            snap = arm.snapshot(q, qd)
            tau = np.array(expr.inverse_dynamics(arm, q, qd, qdd))
            np.testing.assert_allclose(tau, snap.M @ qdd + snap.n, rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.array(expr.mass_matrix(arm, q)), snap.M,
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.array(expr.task_position(arm, q)), snap.x,
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.array(tau_fn(q, qd, qdd)).ravel(), tau,
                                       rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.array(x_fn(q)).ravel(), snap.x, rtol=0, atol=1e-12)
        # Vectorised over a time series at once.
        Q, QD, QDD = rng.uniform(-3, 3, size=(3, 7, n))
        series = np.column_stack(expr.inverse_dynamics(arm, Q, QD, QDD))
        for k in range(7):
            snap = arm.snapshot(Q[k], QD[k])
            np.testing.assert_allclose(series[k], snap.M @ QDD[k] + snap.n, rtol=0, atol=1e-12)


def test_refuses_non_planar_robot():
    class Other:
        name = "urdf arm"

    with pytest.raises(UserInputError, match="planar arm only"):
        optimal.check_robot(Other())
    with pytest.raises(UserInputError, match="objective"):
        optimal.OptimalOptions(objective="fastest")
    with pytest.raises(UserInputError, match="tube"):
        optimal.OptimalOptions(tube=-1.0)


@pytest.fixture(scope="session")
def solvers():
    return {name: optimal.OptimalSolver(name) for name in ("short", "long")}


@pytest.mark.parametrize("scenario", ["short", "long"])
@pytest.mark.parametrize("rest", [False, True])
def test_bounded_optimum_converges(solvers, scenario, rest):
    result = solvers[scenario].solve(bounds=True, rest=rest)
    meta = result.meta
    assert meta["ipopt_status"] == "Solve_Succeeded" and meta["optimal"]
    assert meta["constraint_violation"] < 1e-8
    assert meta["integration_residual"] < 1e-12
    values = tm.metrics(result)
    assert not any(values["over_limit_fraction"])
    assert values["max_tracking_error"] <= optimal.DEFAULT_TUBE * (1 + 1e-8)
    # The series are the simulation's: eq. 9 between samples and tau = M qdd + n.
    arm = solvers[scenario].scenario.robot
    for k in (0, result.steps // 2, result.steps - 2):
        snap = arm.snapshot(result.q[k], result.qd[k])
        np.testing.assert_allclose(result.tau[k], snap.M @ result.qdd[k] + snap.n, atol=1e-9)
        dt = result.dt
        np.testing.assert_allclose(result.q[k + 1], result.q[k] + result.qd[k] * dt
                                   + 0.5 * result.qdd[k] * dt * dt, atol=1e-12)
    if rest:
        assert values["final_joint_speed_norm"] < 1e-9
        # Rest is a constraint: it cannot make the optimum cheaper.
        free_end = solvers[scenario].solve(bounds=True, rest=False)
        assert values["torque_norm_sq_integral"] >= tm.metrics(free_end)["torque_norm_sq_integral"] - 1e-6


@pytest.mark.parametrize("scenario", ["short", "long"])
def test_tube_optimum_is_a_lower_bound(solvers, scenario):
    """Every local run whose tracking stays in the tube is a feasible point of the tube
    problem (same grid, same integration, same start), so it cannot cost less."""
    free = solvers[scenario].solve(bounds=False, rest=False)
    assert free.meta["ipopt_status"] == "Solve_Succeeded"
    best = tm.metrics(free)["torque_norm_sq_integral"]
    loaded = solvers[scenario].scenario
    checked = 0
    for method in ("mtn", "mtnd", "mbp", "mbpd"):
        values = tm.metrics(tm.simulate(loaded.problem(), tm.make_method(method)))
        if values["max_tracking_error"] <= optimal.DEFAULT_TUBE:
            checked += 1
            assert best <= values["torque_norm_sq_integral"] * (1 + 1e-9), method
    assert checked == 4


@pytest.mark.parametrize("scenario, tolerance", [("short", 0.2), ("long", 0.5)])
def test_margin_admits_the_limits(solvers, scenario, tolerance):
    margin = solvers[scenario].margin(tolerance=tolerance)
    assert margin.infeasible < margin.feasible <= 1.0
    assert margin.feasible - margin.infeasible <= tolerance
    result = margin.result
    assert result.meta["ipopt_status"] == "Solve_Succeeded"
    assert result.meta["peak_normalised_torque"] <= margin.feasible + 1e-8


def test_result_saves_and_tabulates(solvers, tmp_path):
    bounded = solvers["short"].solve(bounds=True, rest=False)
    at_rest = solvers["short"].solve(bounds=True, rest=True)
    path = bounded.save(tmp_path / "short_optimal.npz")
    loaded = tm.Result.load(path)
    assert loaded.meta["method"] == "optimal"
    np.testing.assert_array_equal(loaded.tau, bounded.tau)
    runs = {("short", "mtnd"): tm.simulate(solvers["short"].scenario.problem(),
                                           tm.make_method("mtnd"))}
    rows = optimal.comparison_rows(runs, {"short": {"bounded": bounded,
                                                    "bounded_rest": at_rest}})
    by_method = {row["method"]: row for row in rows}
    assert by_method["optimal (bounded)"]["ratio_bounded"] == pytest.approx(1.0)
    assert by_method["optimal (bounded, at rest)"]["ratio_bounded_rest"] == pytest.approx(1.0)
    assert by_method["mtnd"]["in_bounds"] is False  # MTND exceeds joint 3 on short
    text = optimal.comparison_markdown(rows)
    assert text.count("\n") == len(rows) + 1 and "| short | mtnd |" in text
