"""The whole-motion optimum in a study: one optimum per motion with its feasibility
label, the goal's parts on every row, ``optimum_ratio`` as the quotient of the two
integrals, the summary's numbers recomputed from the rows, and bad ``optimal`` entries
refused when the study loads."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("pyarrow")
pytest.importorskip("casadi")

from torquemin.core.metrics import metrics  # noqa: E402
from torquemin.core.result import Result  # noqa: E402
from torquemin.core.stability import TRACKING, TRACKING_TOL, goal  # noqa: E402
from torquemin.optimal import DEFAULT_TUBE, SUCCESS, SolverSettings, check_robot  # noqa: E402
from torquemin.sweeps import optimum  # noqa: E402
from torquemin.sweeps.study import StudyError, build_robot, study_from_dict  # noqa: E402
from torquemin.sweeps.summarize import joined_runs, summarize  # noqa: E402
from torquemin.sweeps.sweep import load_table, run_sweep  # noqa: E402

ROBOT = {"kind": "planar", "name": "report 3R arm", "link_lengths": [1.0, 1.0, 1.0],
         "link_masses": [10.0, 10.0, 10.0], "gravity": [0.0, 0.0],
         "torque_limits": [54.0, 24.0, 6.0], "q0_deg": [-45.0, 135.0, -135.0]}

#: Three short motions on a 4 ms grid (the optimum takes about a second each), the
#: optimum and two methods: 9 runs.
TINY = {
    "name": "tiny", "seed": 3, "robot": ROBOT,
    "motions": {"count": 3, "length": [0.03, 0.08], "acceleration": [2.0, 3.0],
                "joint_range_deg": [-170, 170], "min_singular_value": 0.2,
                "workspace_margin": 0.05},
    "control": {"dt": 0.004, "kp": 10.0, "kd": 1.0},
    "methods": [{"name": "optimal"}, {"name": "mtnd"}, {"name": "mbpbd"}],
}


def tiny(**changes) -> dict:
    data = copy.deepcopy(TINY)
    data.update(changes)
    return data


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    study = study_from_dict(tiny(), name="tiny")
    report = run_sweep(study, out, workers=0, progress=False, keep_series=True)
    assert report.computed == 9 and report.failed == 0
    return study, out


def test_each_motion_has_its_optimum_with_a_feasibility_label(swept):
    study, out = swept
    rows = load_table(out).to_pylist()
    optima = [r for r in rows if r["method"] == "optimal"]
    assert sorted(r["motion_id"] for r in optima) == sorted(m.motion_id for m in study.motions)
    for row in optima:
        assert json.loads(row["params"]) == {"bounds": True, "rest": True, "tube": DEFAULT_TUBE}
        assert row["param_tube"] == DEFAULT_TUBE and row["param_bounds"] is True
        assert row["feasibility"] == optimum.feasibility(row["ipopt_status"])
        if row["feasibility"] == "feasible":  # inside the box, at rest, in the tube
            assert row["bounded_ok"] and row["rest_ok"] and row["tracking_ok"]
            assert row["max_tracking_error"] <= DEFAULT_TUBE + TRACKING_TOL
    methods = [r for r in rows if r["method"] != "optimal"]
    assert all(r["ipopt_status"] is None for r in methods)


def test_feasibility_labels_of_ipopt_statuses():
    assert optimum.feasibility(SUCCESS) == "feasible"
    assert optimum.feasibility("Infeasible_Problem_Detected") == "infeasible"
    for status in ("Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded",
                   "Restoration_Failed", None):
        assert optimum.feasibility(status) == "unknown"


def test_rows_carry_the_goal_of_their_saved_series(swept):
    study, out = swept
    motions = {m.motion_id: m for m in study.motions}
    for row in load_table(out).to_pylist():
        result = Result.load(out / row["series_file"])
        motion = motions[row["motion_id"]]
        problem = optimum.motion_problem(motion, build_robot(motion.robot))
        report = goal(result, problem)
        assert row["goal_ok"] == report["ok"]
        for key in ("bounded_ok", "rest_ok", "tracking_ok", "chatter_ok"):
            assert row[key] == report[key], key


def test_optimum_ratio_is_the_quotient_of_the_two_integrals(swept):
    _, out = swept
    rows = joined_runs(out).to_pylist()
    integral = {r["run_id"]: metrics(Result.load(out / r["series_file"]))[
        "torque_norm_sq_integral"] for r in rows}
    optima = {r["motion_id"]: r for r in rows if r["method"] == "optimal"}
    ratios = 0
    for row in rows:
        best = optima[row["motion_id"]]
        assert row["motion_feasibility"] == best["feasibility"]
        if best["feasibility"] != "feasible":
            assert row["optimum_ratio"] is None
            continue
        expected = integral[row["run_id"]] / integral[best["run_id"]]
        assert row["optimum_ratio"] == pytest.approx(expected, rel=1e-12)
        assert row["optimum_integral"] == pytest.approx(integral[best["run_id"]], rel=1e-12)
        ratios += 1
    if not ratios:
        pytest.skip("no motion of the tiny study was feasible on this platform")


def test_summary_json_recomputed_from_the_rows(swept, capsys):
    from torquemin.cli import main

    _, out = swept
    assert main(["summarize", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = joined_runs(out).to_pylist()
    assert len(report["methods"]) == 3
    for entry in report["methods"]:
        assert {"method", "params", "runs", "feasible_runs", "success_on_feasible",
                "optimum_ratio_median", "optimum_ratio_p95", "in_box_on_infeasible",
                "unknown_runs"} <= set(entry)
        group = [r for r in rows if r["method"] == entry["method"]
                 and json.loads(r["params"]) == entry["params"]]
        assert entry["runs"] == len(group) == 3
        feasible = [r for r in group if r["motion_feasibility"] == "feasible"]
        infeasible = [r for r in group if r["motion_feasibility"] == "infeasible"]
        assert entry["feasible_runs"] == len(feasible)
        assert entry["unknown_runs"] == len(group) - len(feasible) - len(infeasible)
        if feasible:
            assert entry["success_on_feasible"] == pytest.approx(
                np.mean([r["outcome"] == "ok" and r["goal_ok"] for r in feasible]))
            ratios = [r["optimum_ratio"] for r in feasible]
            assert entry["optimum_ratio_median"] == pytest.approx(np.median(ratios))
            assert entry["optimum_ratio_p95"] == pytest.approx(np.percentile(ratios, 95))
        else:
            assert entry["success_on_feasible"] is None
            assert entry["optimum_ratio_median"] is None
        if infeasible and entry["method"] != "optimal":  # the optimum's: no run
            assert entry["in_box_on_infeasible"] == pytest.approx(
                np.mean([max(r["over_limit_fraction"]) == 0 for r in infeasible]))
            assert entry["deviation_median_on_infeasible"] == pytest.approx(
                np.median([r["max_tracking_error"] for r in infeasible]))
        else:
            assert entry["in_box_on_infeasible"] is None
    optimal = next(e for e in report["methods"] if e["method"] == "optimal")
    if optimal["feasible_runs"]:  # the optimum is its own reference
        assert optimal["optimum_ratio_median"] == 1.0
        assert optimal["success_on_feasible"] == 1.0


def test_within_limits_needs_the_task_kept(swept):
    _, out = swept
    summary = summarize(out)
    rows = joined_runs(out).to_pylist()
    for entry in summary.rows:
        group = [r for r in rows if r["method"] == entry["method"]
                 and r["params"] == entry["params_json"]]
        kept = [r["outcome"] == "ok" and max(r["over_limit_fraction"]) == 0
                and r["max_tracking_error"] < TRACKING + TRACKING_TOL for r in group]
        assert entry["within_limits"] == pytest.approx(np.mean(kept))
    assert "optimum_ratio.png" in {p.name for p in summary.figures} or not any(
        r["optimum_ratio"] for r in rows)


def test_a_failing_optimum_is_a_row_not_a_crashed_sweep(tmp_path, monkeypatch):
    data = tiny(methods=[{"name": "optimal"}])
    data["motions"] = dict(data["motions"], count=1)
    monkeypatch.setattr(optimum, "SETTINGS", SolverSettings(max_iter=1, coarse_factor=0))
    run_sweep(study_from_dict(data, name="tiny"), tmp_path / "a", workers=0, progress=False)
    (row,) = load_table(tmp_path / "a").to_pylist()
    assert row["outcome"] == "ok" and row["ipopt_status"] != SUCCESS
    assert row["feasibility"] == "unknown"

    def boom(*args, **kwargs):
        raise RuntimeError("IPOPT went away")

    monkeypatch.setattr("torquemin.sweeps.sweep.solve_motion", boom)
    run_sweep(study_from_dict(data, name="tiny"), tmp_path / "b", workers=0, progress=False)
    (row,) = joined_runs(tmp_path / "b").to_pylist()
    assert row["outcome"] == "raised" and "IPOPT went away" in row["error"]
    assert row["feasibility"] == "unknown" and row["motion_feasibility"] == "unknown"


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("entry, field", [
    ({"name": "optimal", "horizon": 3}, "methods[0].horizon"),
    ({"name": "optimal", "preview_steps": [1, 10]}, "methods[0].preview_steps"),
    ({"name": "optimal", "tube": [0.002, -1.0]}, "methods[0].tube"),
    ({"name": "optimal", "tube": "wide"}, "methods[0].tube"),
    ({"name": "optimal", "bounds": 1}, "methods[0].bounds"),
    ({"name": "optimal", "rest": []}, "methods[0].rest"),
])
def test_bad_optimal_entries_are_refused_at_load(entry, field):
    with pytest.raises(StudyError) as info:
        study_from_dict(tiny(methods=[entry]), name="tiny")
    assert info.value.field == field and "\n" not in str(info.value)


def test_optimal_grid_expands_and_duplicates_are_refused():
    study = study_from_dict(tiny(methods=[{"name": "optimal", "tube": [0.002, 0.0005],
                                           "rest": [True, False]}]), name="tiny")
    assert len(study.method_sets) == 4
    assert {p["tube"] for _, p in study.method_sets} == {0.002, 0.0005}
    with pytest.raises(StudyError, match="twice"):
        study_from_dict(tiny(methods=["optimal", {"name": "optimal", "tube": 0.002}]),
                        name="tiny")


def test_a_robot_the_optimum_refuses_refuses_the_study(monkeypatch):
    def planar_refused(robot):
        check_robot(robot)
        raise optimum.UserInputError("not this one", field="robot.kind")

    monkeypatch.setattr(optimum, "check_robot", planar_refused)
    data = tiny(methods=[{"name": "mtnd"}, {"name": "optimal"}])
    with pytest.raises(StudyError) as info:
        study_from_dict(data, name="tiny")
    assert info.value.field == "methods[1].name" and "not this one" in str(info.value)
    study_from_dict(tiny(methods=[{"name": "mtnd"}]), name="tiny")  # no optimum: fine


def test_a_robot_the_optimum_does_not_support_is_refused_at_load(tmp_path, capsys):
    """The optimum transcribes the planar arm and URDF robots (check_robot refuses a
    robot of another kind, naming robot.kind); a study of a robot the optimum refuses,
    or of a pose scenario (not a line), is refused when it loads, in one line, with
    exit 2."""
    pytest.importorskip("pinocchio")
    from torquemin.cli import main
    from torquemin.scenarios import load_scenario

    check_robot(load_scenario("panda_pose").robot)  # a URDF pose task: transcribed

    class Custom:  # a user's own Robot: no CasADi dynamics
        name = "custom"
        task = "position"

    with pytest.raises(optimum.UserInputError) as err:
        check_robot(Custom())
    assert err.value.field == "robot.kind"
    path = tmp_path / "pose.toml"
    path.write_text('name = "pose"\n[motions]\nscenarios = ["panda_pose"]\n'
                    '[[methods]]\nname = "optimal"\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "motions.scenarios" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_sweep_jit_compiles_each_optimum_and_says_so(tmp_path, monkeypatch):
    """``run_sweep(..., jit=True)`` (``torquemin sweep --jit``) hands the optimum runs
    settings with ``jit``; their rows record it; without gcc the sweep is refused
    before anything is written."""
    import shutil

    from torquemin.optimal import Transcription

    data = tiny(methods=[{"name": "optimal"}, {"name": "mtnd"}])
    data["motions"] = dict(data["motions"], count=1)
    monkeypatch.setattr(optimum, "SETTINGS", SolverSettings(max_iter=2, coarse_factor=0))
    asked = []
    made = Transcription.__init__

    def recording(self, scenario, grid, options, settings):
        asked.append(settings.jit)
        made(self, scenario, grid, options,  # the flag seen, no compiler run
             dataclasses.replace(settings, jit=False))

    monkeypatch.setattr(Transcription, "__init__", recording)
    run_sweep(study_from_dict(data, name="tiny"), tmp_path / "a", workers=0,
              progress=False, jit=True)
    rows = {r["method"]: r for r in load_table(tmp_path / "a").to_pylist()}
    assert asked == [True]
    assert json.loads(rows["optimal"]["solver_settings"])["jit"] is True
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(optimum.UserInputError) as err:
        run_sweep(study_from_dict(data, name="tiny"), tmp_path / "b", workers=0,
                  progress=False, jit=True)
    assert err.value.field == "--jit" and not (tmp_path / "b").exists()


def test_a_screened_optimum_stops_where_its_coarse_stage_fails(tmp_path, monkeypatch):
    """A study's optimum screens by default: when the coarse stage ends without a
    solution (here: out of iterations), the row is that stage's alone, its status and
    label, and the fine grid is never built; ``screen=False`` (``torquemin sweep
    --no-screen``) runs the fine-grid cascade on the same motion, and so does a screened
    solve whose coarse grid has fewer than ``SCREEN_MIN_INTERVALS`` intervals over the
    motion (0.289 s: 36 intervals of 8 ms, 14 of 20 ms) or whose coarse stage stopped
    at the CPU cap."""
    from torquemin.optimal import Transcription
    from torquemin.optimal.solver import SCREEN_MIN_INTERVALS

    data = tiny(methods=[{"name": "optimal"}])
    data["motions"] = dict(data["motions"], count=1)
    study = study_from_dict(data, name="tiny")
    duration = study.motions[0].trajectory().duration
    assert duration / 0.008 >= SCREEN_MIN_INTERVALS > duration / 0.02
    assert optimum.SETTINGS.screen
    built = []
    made = Transcription.__init__

    def recording(self, scenario, grid, options, settings):
        built.append(grid.dt)
        made(self, scenario, grid, options, settings)

    monkeypatch.setattr(Transcription, "__init__", recording)
    cases = (("screened", True, 2, {"max_iter": 2}), ("whole", False, 2, {"max_iter": 2}),
             ("short", True, 5, {"max_iter": 2}),
             ("capped", True, 2, {"max_iter": 3000, "max_seconds": 1e-6}))
    for folder, screen, factor, changes in cases:
        monkeypatch.setattr(optimum, "SETTINGS", dataclasses.replace(
            optimum.SETTINGS, coarse_factor=factor, **{"max_seconds": 0.0, **changes}))
        built.clear()
        run_sweep(study, tmp_path / folder, workers=0, progress=False, screen=screen)
        (row,) = load_table(tmp_path / folder).to_pylist()
        stages = [s["name"] for s in json.loads(row["ipopt_stages"])]
        assert row["outcome"] == "ok"
        assert json.loads(row["solver_settings"])["screen"] is screen
        coarse = pytest.approx(0.004 * factor)
        if folder == "screened":
            assert stages == ["coarse"] and built == [coarse]
            assert row["ipopt_status"] == "Maximum_Iterations_Exceeded"
            assert row["feasibility"] == "unknown" and row["screened"] is True
            # a coarse iterate: the row keeps the control step, and judges no goal
            assert row["dt"] == pytest.approx(0.004)
            assert all(row[key] is None for key in optimum.GOAL_COLUMNS)
        else:  # the CPU cap says nothing of the motion: not screened
            assert stages[0] == "coarse" and stages[1] == "fine" and len(stages) > 2
            assert row["goal_ok"] is not None and row["screened"] is False
            assert built == [coarse, pytest.approx(0.004)]
            if folder == "capped":
                first = json.loads(row["ipopt_stages"])[0]["status"]
                assert first == "Maximum_CpuTime_Exceeded"
