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
from torquemin.report import comparison  # noqa: E402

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

    with pytest.raises(UserInputError, match="planar arm and URDF robots"):
        optimal.check_robot(Other())
    with pytest.raises(UserInputError, match="objective"):
        optimal.OptimalOptions(objective="fastest")
    with pytest.raises(UserInputError, match="tube"):
        optimal.OptimalOptions(tube=-1.0)


def check_bounded_optimum(solver, rest):
    """IPOPT converges with the box; the result is a simulation-like run inside the
    limits and the tube; rest cannot make it cheaper."""
    result = solver.solve(bounds=True, rest=rest)
    meta = result.meta
    assert meta["ipopt_status"] == "Solve_Succeeded" and meta["optimal"]
    assert meta["constraint_violation"] < 1e-8
    assert meta["integration_residual"] < 1e-12
    values = tm.metrics(result)
    assert not any(values["over_limit_fraction"])
    assert values["max_tracking_error"] <= optimal.DEFAULT_TUBE * (1 + 1e-8)
    # The series are the simulation's: eq. 9 between samples and tau = M qdd + n.
    arm = solver.scenario.robot
    dt = result.dt
    for k in (0, result.steps // 2, result.steps - 2):
        snap = arm.snapshot(result.q[k], result.qd[k])
        np.testing.assert_allclose(result.tau[k], snap.M @ result.qdd[k] + snap.n, atol=1e-9)
        np.testing.assert_allclose(result.q[k + 1], result.q[k] + result.qd[k] * dt
                                   + 0.5 * result.qdd[k] * dt * dt, atol=1e-12)
    if rest:
        assert values["final_joint_speed_norm"] < 1e-9
        free_end = solver.solve(bounds=True, rest=False)  # solved once, cached
        assert (values["torque_norm_sq_integral"]
                >= tm.metrics(free_end)["torque_norm_sq_integral"] - 1e-6)
    return result


def check_lower_bound(solver):
    """Every local run whose tracking stays in the tube is a feasible point of the tube
    problem (same grid, same integration, same start), so it cannot cost less."""
    free = solver.solve(bounds=False, rest=False)
    assert free.meta["ipopt_status"] == "Solve_Succeeded"
    best = tm.metrics(free)["torque_norm_sq_integral"]
    checked = 0
    for method in ("mtn", "mtnd", "mbp", "mbpd"):
        values = tm.metrics(tm.simulate(solver.scenario.problem(), tm.make_method(method)))
        if values["max_tracking_error"] <= optimal.DEFAULT_TUBE:
            checked += 1
            assert best <= values["torque_norm_sq_integral"] * (1 + 1e-9), method
    assert checked == 4
    # The bounded local methods against the bounded optimum, where they are feasible
    # points of it (in bounds, inside the tube).
    bounded = tm.metrics(solver.solve(bounds=True, rest=False))["torque_norm_sq_integral"]
    for method in ("mbpb", "mbpbd", "mbpbr"):
        values = tm.metrics(tm.simulate(solver.scenario.problem(), tm.make_method(method)))
        if not any(values["over_limit_fraction"]) and \
                values["max_tracking_error"] <= optimal.DEFAULT_TUBE:
            assert bounded <= values["torque_norm_sq_integral"] * (1 + 1e-9), method


def check_bounded_preview_ratio(solver, at_rest):
    """Issue 5's torque goal: mbpbr, which meets the bounded-and-stable goal
    (tests/test_mbpb.py), costs at most 1.5 times the bounded at-rest optimum on long.
    Returns its ratio (on short it is about 2.1; README)."""
    problem = solver.scenario.problem()
    cost = tm.metrics(tm.simulate(problem, tm.make_method("mbpbr")))["torque_norm_sq_integral"]
    ratio = cost / tm.metrics(at_rest)["torque_norm_sq_integral"]
    if solver.scenario.name == "long":
        assert ratio <= 1.5
    return ratio


def check_margin(solver, tolerance):
    margin = solver.margin(tolerance=tolerance)
    assert margin.infeasible < margin.feasible <= 1.0
    assert margin.feasible - margin.infeasible <= tolerance
    result = margin.result
    assert result.meta["ipopt_status"] == "Solve_Succeeded"
    assert result.meta["limit_scaling_used"] <= margin.feasible + 1e-8
    return margin


def check_save_and_table(solver, bounded, at_rest, tmp_path):
    name = solver.scenario.name
    loaded = tm.Result.load(bounded.save(tmp_path / f"{name}_optimal.npz"))
    assert loaded.meta["method"] == "optimal"
    np.testing.assert_array_equal(loaded.tau, bounded.tau)
    runs = {(name, "mtnd"): tm.simulate(solver.scenario.problem(), tm.make_method("mtnd"))}
    rows = comparison.comparison_rows(runs, {name: {"bounded": bounded, "bounded_rest": at_rest}})
    by_method = {row["method"]: row for row in rows}
    assert by_method["optimal (bounded)"]["ratio_bounded"] == pytest.approx(1.0)
    assert by_method["optimal (bounded, at rest)"]["ratio_bounded_rest"] == pytest.approx(1.0)
    assert by_method["mtnd"]["in_bounds"] is False  # MTND exceeds joint 3 on both
    text = comparison.comparison_markdown(rows)
    assert text.count("\n") == len(rows) + 1 and f"| {name} | mtnd |" in text


# One test per scenario, so that under pytest-xdist each scenario's transcription is
# built and each variant solved once, on one worker.
@pytest.mark.parametrize("scenario", ["short", "long"])
def test_whole_motion_optimum(scenario, tmp_path):
    solver = optimal.OptimalSolver(scenario)
    bounded = check_bounded_optimum(solver, rest=False)
    at_rest = check_bounded_optimum(solver, rest=True)
    check_lower_bound(solver)
    check_bounded_preview_ratio(solver, at_rest)
    # The bisection on s: on short the unbounded optimum needs 1.5x the limits, so the
    # bisection must work its way under 1; on long it already fits (peak 0.82), so a
    # tolerance of 1 checks that without spending trials.
    check_margin(solver, tolerance=0.2 if scenario == "short" else 1.0)
    check_save_and_table(solver, bounded, at_rest, tmp_path)
    if scenario == "short":
        # A bounded PTR run as the warm start (no coarse stage) reaches the same optimum.
        from torquemin.scenarios.run import run_scenario

        again = solver.solve(bounds=True, rest=True, warm_start=run_scenario(scenario, "ptr"))
        assert again.meta["ipopt_status"] == "Solve_Succeeded"
        assert [s["name"] for s in again.meta["stages"]] == ["fine"]
        assert again.meta["objective"] == pytest.approx(at_rest.meta["objective"], rel=1e-6)


def test_cli_optimal(tmp_path, capsys):
    """A small scenario through the CLI: JSON with IPOPT's status, a saved result, and
    a one-line error for a bad option."""
    import json

    from torquemin.cli import main

    from test_cli import GOOD  # the CLI tests' small scenario, slowed to fit the box

    scenario = tmp_path / "small.toml"
    scenario.write_text(GOOD.replace("duration = 0.3", "duration = 0.5"))
    code = main(["optimal", "-s", str(scenario), "--bounds", "--rest", "--json",
                 "--out", str(tmp_path / "out")])
    out = capsys.readouterr()
    assert code == 0, out.err
    values = json.loads(out.out)
    assert values["method"] == "optimal"
    assert values["optimal"]["ipopt_status"] == "Solve_Succeeded"
    assert values["final_joint_speed_norm"] < 1e-9
    saved = tm.Result.load(tmp_path / "out" / "small_optimal.npz")
    assert saved.meta["optimal"] is True
    code = main(["optimal", "-s", str(scenario), "--objective", "fastest"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "objective" in err
    code = main(["optimal", "-s", str(scenario), "--exact", "--tube", "0.001"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "--exact or --tube" in err
    assert saved.meta["params"]["tube"] == optimal.DEFAULT_TUBE  # the default, not exact
    assert values["step_time_us_median"] is None  # one NLP solve: nothing was timed


@pytest.mark.slow
def test_a_compiled_nlp_gives_the_same_optimum(monkeypatch):
    """``SolverSettings(jit=True)`` compiles the fine grid's NLP (gcc) and IPOPT takes
    the same steps: the same status, iterations and integral; without a compiler it is
    refused in one line naming ``jit``."""
    import shutil

    import casadi

    if shutil.which("gcc") is None:
        pytest.skip("no gcc on the PATH for CasADi's jit")
    made = []  # the options of every IPOPT instance made
    nlpsol = casadi.nlpsol
    monkeypatch.setattr(casadi, "nlpsol",
                        lambda *args: made.append(args[3]) or nlpsol(*args))
    plain, compiled = (optimal.solve_optimal("short", tube=2e-3, settings=optimal.SolverSettings(
        coarse_factor=0, jit=jit)) for jit in (False, True))
    assert [bool(opts.get("jit")) for opts in made] == [False, True]  # compiled: the second
    assert plain.meta["ipopt_status"] == compiled.meta["ipopt_status"] == "Solve_Succeeded"
    assert plain.meta["ipopt_iterations"] == compiled.meta["ipopt_iterations"]
    a, b = (tm.metrics(r)["torque_norm_sq_integral"] for r in (plain, compiled))
    assert b == pytest.approx(a, rel=1e-9)
    np.testing.assert_allclose(compiled.tau, plain.tau, atol=1e-7)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(UserInputError) as err:
        optimal.solve_optimal("short", settings=optimal.SolverSettings(jit=True))
    assert err.value.field == "jit"
