"""Studies and sweeps: the motion generator, execution (local processes, in process, a
Dask cluster), durability and resume, error rows, bad input, and the summary."""

from __future__ import annotations

import copy
import socket
from pathlib import Path

import numpy as np
import pytest

from torquemin.errors import UserInputError
from torquemin.methods import registry
from torquemin.methods.mtn import MTND
from torquemin.core.result import Result
from torquemin.sweeps.study import (QUINTIC_PEAK_ACCELERATION, StudyError, build_robot,
                                    study_from_dict)
from torquemin.sweeps import sweep as sweep_module
from torquemin.sweeps.sweep import SchedulerError, SweepFolderError, load_table, run_sweep
from study_tables import CONTROL, MOTIONS, ROBOT  # noqa: E402

pytest.importorskip("pyarrow")


#: A few short motions, three methods, two values of two parameters: 15 runs.
SMALL = {
    "name": "small", "seed": 3, "robot": ROBOT,
    "motions": dict(MOTIONS), "control": dict(CONTROL),
    "methods": [{"name": "mtn"}, {"name": "mtnd", "damping": [5.0, 10.0]},
                {"name": "mbp", "preview_steps": [1, 10]}],
}
#: Columns that depend on the machine or the moment, not on the computation.
VOLATILE = {"session", "finished_at", "wall_time_s", "step_time_us_median", "model_time_us_median",
            "control_step_us_median", "host"}


def small(**changes):
    data = copy.deepcopy(SMALL)
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            data[section][sub] = value
        else:
            data[section] = value
    return study_from_dict(data, name="small")


def rows_by_id(folder) -> dict[str, dict]:
    table = load_table(folder)
    return {row["run_id"]: row for row in table.to_pylist()}


def stable(rows: dict[str, dict]) -> dict[str, dict]:
    return {rid: {k: v for k, v in row.items() if k not in VOLATILE}
            for rid, row in rows.items()}


def raw_row_count(folder) -> int:
    import pyarrow.parquet as pq

    return sum(pq.read_metadata(p).num_rows for p in (folder / "runs").glob("part-*.parquet"))


# ---------------------------------------------------------------- the motion generator
def test_random_motions_are_valid_and_reproducible():
    study = small(motions__count=8, motions__profile="bang_bang_line")
    robot = build_robot(ROBOT)
    for motion in study.motions:
        q0 = np.array(motion.q0)
        assert np.all(np.abs(q0) <= np.deg2rad(170))
        sigma = np.linalg.svd(robot.snapshot(q0, np.zeros(3)).J, compute_uv=False)
        assert sigma.min() >= 0.2 and np.isclose(sigma.min(), motion.start_sigma_min)
        np.testing.assert_allclose(robot.task_value(q0), motion.start, atol=1e-12)
        assert 0.03 <= motion.length <= 0.08 and 2.0 <= motion.acceleration <= 3.0
        traj = motion.trajectory()
        robot.check_reachable(traj.path_points(), margin=0.05)  # raises if not
        # the peak path acceleration of the line is the drawn one
        times = np.linspace(0, traj.duration, 2001)[1:-1]
        peak = max(np.linalg.norm(traj.sample(t)[2]) for t in times)
        assert np.isclose(peak, motion.acceleration, rtol=1e-9)
        assert traj.duration >= 10 * motion.dt
    again = small(motions__count=8)
    assert [m.q0 for m in again.motions] == [m.q0 for m in study.motions]
    # motion i does not depend on the count: a larger study extends a smaller one
    fewer = small(motions__count=3)
    assert [m.motion_id for m in fewer.motions] == [m.motion_id for m in study.motions[:3]]
    assert [m.displacement for m in fewer.motions] == [m.displacement for m in study.motions[:3]]
    assert fewer.fingerprint == study.fingerprint
    assert small(seed=4).fingerprint != study.fingerprint
    assert small(seed=4).motions[0].q0 != study.motions[0].q0


def test_quintic_motions_have_the_drawn_peak_acceleration():
    study = small(motions__profile="quintic_line")
    for motion in study.motions:
        traj = motion.trajectory()
        times = np.linspace(0, traj.duration, 20001)[1:-1]
        peak = max(np.linalg.norm(traj.sample(t)[2]) for t in times)
        assert np.isclose(peak, motion.acceleration, rtol=1e-6)
    # the constant is s''(tau*) at the root of s''' for s = 10 t^3 - 15 t^4 + 6 t^5
    tau = np.roots([360.0, -360.0, 60.0]).min()
    assert np.isclose(60 * tau - 180 * tau**2 + 120 * tau**3, QUINTIC_PEAK_ACCELERATION)


def test_scenarios_listed_by_name_run_as_they_are():
    from torquemin.scenarios import load_scenario

    study = small(motions__scenarios=["short"], motions__count=1)
    motion = study.motions[-1]
    short = load_scenario("short")
    assert motion.motion_id == "scenario:short" and motion.source == "scenario"
    assert motion.robot_label == "report 3R arm"  # same arm as the study's robot
    np.testing.assert_allclose(motion.displacement, short.trajectory.displacement)
    assert motion.duration == short.trajectory.duration and motion.dt == short.dt
    assert len(study.runs()) == 2 * 5


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("change, field", [
    ({"robot": dict(ROBOT, kind="hexapod")}, "robot.kind"),
    ({"robot": dict(ROBOT, wheels=4)}, "[robot]"),
    ({"methods": [{"name": "nope"}]}, "methods[0].name"),
    ({"methods": [{"name": "mbp", "horizon": [1, 2]}]}, "methods[0]"),
    ({"methods": [{"name": "mbp", "preview_steps": []}]}, "methods[0].preview_steps"),
    ({"methods": [{"name": "mbp", "preview_steps": [0]}]}, "methods[0]"),
    ({"methods": []}, "methods"),
    ({"motions": {"count": 0}}, "motions"),
    ({"motions": dict(SMALL["motions"], length=[0.5, 0.1])}, "motions.length"),
    ({"motions": dict(SMALL["motions"], colour="red")}, "[motions]"),
    ({"motions": dict(SMALL["motions"], length=6.5)}, "motions"),  # longer than the reach
    ({"seed": -1}, "seed"),
])
def test_bad_study_names_the_field(change, field):
    data = copy.deepcopy(SMALL)
    data.update(change)
    with pytest.raises(StudyError) as info:
        study_from_dict(data, name="bad")
    assert str(info.value).startswith(field + ":") or field in str(info.value)
    assert "\n" not in str(info.value)


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from torquemin.cli import main

    path = tmp_path / "bad.toml"
    path.write_text('seed = 1\n[robot]\nkind = "hexapod"\n'
                    '[motions]\ncount = 2\nlength = 0.1\nacceleration = 1.0\n[[methods]]\nname = "mtn"\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: robot.kind") and "\n" not in err


def test_unreachable_scheduler_is_refused(tmp_path):
    pytest.importorskip("distributed")
    with socket.socket() as sock:  # a free port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    with pytest.raises(SchedulerError, match="cannot reach"):
        run_sweep(small(), tmp_path / "out", scheduler=f"tcp://127.0.0.1:{port}")
    with pytest.raises(SchedulerError, match="expected an address"):
        run_sweep(small(), tmp_path / "out", scheduler="127.0.0.1")


def test_folder_of_another_study_is_refused(tmp_path):
    out = tmp_path / "out"
    run_sweep(small(motions__count=1, methods=[{"name": "mtn"}]), out, workers=0,
              progress=False)
    with pytest.raises(SweepFolderError, match="refusing to mix"):
        run_sweep(small(seed=99), out, workers=0, progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(SweepFolderError, match="not empty"):
        run_sweep(small(), tmp_path / "other", workers=0, progress=False)


# ---------------------------------------------------------------- execution
def test_local_workers_and_dask_cluster_give_the_same_table(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    # (the 5 s to reach the scheduler and see a worker is for a user's typo; a machine
    # loaded with other jobs took longer once, and this test is about the table)
    monkeypatch.setattr(sweep_module, "CONNECT_TIMEOUT_S", 60.0)
    study = small()
    local = run_sweep(study, tmp_path / "local", workers=2, progress=False)
    assert (local.computed, local.failed, local.remaining) == (15, 0, 0)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = run_sweep(study, tmp_path / "dask", scheduler=cluster.scheduler_address,
                           progress=False)
    assert remote.computed == 15
    a, b = rows_by_id(tmp_path / "local"), rows_by_id(tmp_path / "dask")
    assert set(a) == {r.run_id for r in study.runs()} and len(a) == 15
    assert stable(a) == stable(b)
    row = next(iter(a.values()))
    assert row["outcome"] == "ok" and row["error"] is None and row["version"]
    assert sum(row[f"status_{k}"] for k in ("ok", "bound_active", "infeasible_relaxed",
                                            "singular_damped", "solver_inexact")) == row["steps"]


def test_interrupted_sweep_resumes_without_recomputing(tmp_path):
    study = small()
    out = tmp_path / "out"
    first = run_sweep(study, out, workers=1, max_runs=6, progress=False)
    assert (first.computed, first.remaining) == (6, 9)
    before = rows_by_id(out)
    assert len(before) == 6
    second = run_sweep(study, out, workers=2, progress=False)
    assert (second.skipped, second.computed, second.remaining) == (6, 9, 0)
    after = rows_by_id(out)
    assert set(after) == {r.run_id for r in study.runs()}
    assert raw_row_count(out) == 15  # every combination exactly once on disk
    for rid, row in before.items():  # the finished rows were kept, not recomputed
        assert after[rid] == row
    assert {after[rid]["session"] for rid in set(after) - set(before)} != \
        {row["session"] for row in before.values()}
    third = run_sweep(study, out, workers=2, progress=False)
    assert (third.skipped, third.computed) == (15, 0)


def test_rows_of_other_code_are_kept_but_named(tmp_path, monkeypatch, capsys):
    """A run id does not change with the code, so a resumed sweep reuses rows that older
    code computed: each row carries the code fingerprint, and a resume or a summary
    over rows of other code says so in one line."""
    from torquemin._version import code_fingerprint
    from torquemin.sweeps import sweep
    from torquemin.sweeps.summarize import summarize

    study = small()
    out = tmp_path / "out"
    run_sweep(study, out, workers=0, max_runs=3, progress=False)
    assert {row["code"] for row in rows_by_id(out).values()} == {code_fingerprint()}
    assert "other torquemin code" not in capsys.readouterr().err
    assert not any("other torquemin code" in w for w in summarize(out, figures=False).warnings)

    monkeypatch.setattr(sweep, "code_fingerprint", lambda: "0" * 12)  # "the code changed"
    again = run_sweep(study, out, workers=0, max_runs=2, progress=False)
    assert (again.skipped, again.computed) == (3, 2)  # kept, not recomputed
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(
        f"warning: 3 of the 3 finished runs in {out} were computed by other torquemin "
        "code (this code is 000000000000;")
    codes = sorted(row["code"] for row in rows_by_id(out).values())
    assert codes == ["0" * 12] * 2 + [code_fingerprint()] * 3
    warnings = [w for w in summarize(out, figures=False).warnings if "other torquemin" in w]
    assert len(warnings) == 1 and warnings[0].startswith("warning: 3 of the 5 finished runs")


class Failing(MTND):
    """MTND that raises on purpose for damping = 5 (a stand-in for a breakdown)."""

    def step(self, problem, snap, t):
        if self.params.damping == 5.0 and t > 0.01:
            raise RuntimeError("deliberate failure")
        return super().step(problem, snap, t)


def test_a_run_that_raises_becomes_an_error_row(tmp_path, monkeypatch):
    monkeypatch.setitem(registry.METHODS, "mtnd", Failing)
    study = small()
    report = run_sweep(study, tmp_path / "out", workers=0, progress=False)
    assert (report.computed, report.failed, report.remaining) == (15, 3, 0)
    rows = rows_by_id(tmp_path / "out")
    failed = [r for r in rows.values() if r["outcome"] != "ok"]
    assert len(failed) == 3
    for row in failed:
        assert row["method"] == "mtnd" and row["param_damping"] == 5.0
        assert row["outcome"] == "raised"
        assert row["error"] == "RuntimeError: deliberate failure"
        assert row["peak_normalised_torque"] is None
    assert all(r["error"] is None for r in rows.values() if r["outcome"] == "ok")


def test_retry_failed_computes_the_failed_runs_again(tmp_path, monkeypatch):
    """``--retry-failed``: after the failing method is mended, a rerun without the flag
    keeps the error rows; with it, it computes exactly the failed runs again, and the
    table keeps their new rows (one per run id), the others untouched."""
    monkeypatch.setitem(registry.METHODS, "mtnd", Failing)
    out = tmp_path / "out"
    run_sweep(small(), out, workers=0, progress=False)
    before = rows_by_id(out)
    failed = {rid for rid, r in before.items() if r["outcome"] != "ok"}
    assert len(failed) == 3
    monkeypatch.setitem(registry.METHODS, "mtnd", MTND)  # the mend
    again = run_sweep(small(), out, workers=0, progress=False)
    assert again.computed == 0 and {rid for rid, r in rows_by_id(out).items()
                                     if r["outcome"] != "ok"} == failed
    report = run_sweep(small(), out, workers=0, progress=False, retry_failed=True)
    assert (report.computed, report.failed) == (3, 0)
    after = rows_by_id(out)
    assert set(after) == set(before) and raw_row_count(out) == len(before) + 3
    assert all(after[rid]["outcome"] == "ok" and after[rid]["error"] is None for rid in failed)
    assert stable({k: v for k, v in after.items() if k not in failed}) == stable(
        {k: v for k, v in before.items() if k not in failed})
    assert run_sweep(small(), out, workers=0, progress=False, retry_failed=True).computed == 0


class Interrupting(MTND):
    """Raises KeyboardInterrupt (as Ctrl-C would) in its fourth run."""

    runs = 0

    def __init__(self, **params):
        super().__init__(**params)
        type(self).runs += 1

    def step(self, problem, snap, t):
        if type(self).runs == 4:
            raise KeyboardInterrupt
        return super().step(problem, snap, t)


def test_ctrl_c_keeps_finished_runs_and_the_rerun_completes(tmp_path, monkeypatch):
    study = small(methods=[{"name": "mtnd", "damping": [5.0, 10.0]}])  # 6 runs
    monkeypatch.setitem(registry.METHODS, "mtnd", Interrupting)
    report = run_sweep(study, tmp_path / "out", workers=0, progress=False)
    assert report.interrupted and report.computed == 3
    assert raw_row_count(tmp_path / "out") == 3  # flushed on interrupt
    assert not list((tmp_path / "out" / "runs").glob(".*"))  # no temporary left behind
    monkeypatch.setitem(registry.METHODS, "mtnd", MTND)
    rest = run_sweep(study, tmp_path / "out", workers=0, progress=False)
    assert (rest.skipped, rest.computed, rest.remaining) == (3, 3, 0)


def test_keep_series_saves_each_result(tmp_path):
    study = small(motions__count=2, methods=[{"name": "mtn"}])
    run_sweep(study, tmp_path / "out", workers=0, keep_series=True, progress=False)
    from torquemin.core.metrics import metrics

    for rid, row in rows_by_id(tmp_path / "out").items():
        result = Result.load(tmp_path / "out" / row["series_file"])
        values = metrics(result)
        assert values["peak_normalised_torque"] == row["peak_normalised_torque"]
        assert values["steps"] == row["steps"]


# ---------------------------------------------------------------- summary
def test_summary_groups_and_statistics(tmp_path, monkeypatch):
    from torquemin.sweeps.summarize import REST_SPEED, summarize

    monkeypatch.setitem(registry.METHODS, "mtnd", Failing)
    study = small()
    out = tmp_path / "out"
    run_sweep(study, out, workers=0, progress=False)
    summary = summarize(out)
    rows = {(r["method"], r["params"]): r for r in summary.rows}
    assert list(rows) == [("mtn", "-"), ("mtnd", "damping=5.0"), ("mtnd", "damping=10.0"),
                          ("mbp", "preview_steps=1"), ("mbp", "preview_steps=10")]
    members = {
        ("mtn", "-"): lambda r: r["method"] == "mtn",
        ("mtnd", "damping=5.0"): lambda r: r["method"] == "mtnd" and r["param_damping"] == 5,
        ("mtnd", "damping=10.0"): lambda r: r["method"] == "mtnd" and r["param_damping"] == 10,
        ("mbp", "preview_steps=1"): lambda r: r["method"] == "mbp" and r["param_preview_steps"] == 1,
        ("mbp", "preview_steps=10"): lambda r: r["method"] == "mbp" and r["param_preview_steps"] == 10,
    }
    table = rows_by_id(out)
    for key, row in rows.items():
        group = [r for r in table.values() if members[key](r)]
        assert row["runs"] == len(group) == 3
        done = [r for r in group if r["outcome"] == "ok"]
        assert row["failed"] == len(group) - len(done)
        at_rest = sum(r["final_joint_speed_norm"] < REST_SPEED for r in done)
        assert row["at_rest"] == at_rest / 3
        within = sum(max(r["over_limit_fraction"]) == 0 and r["max_tracking_error"] < 2e-3
                     for r in done)
        assert row["within_limits"] == within / 3
        if done:
            peaks = [r["peak_normalised_torque"] for r in done]
            assert row["peak_norm_torque_median"] == pytest.approx(np.median(peaks))
            assert row["peak_norm_torque_p95"] == pytest.approx(np.percentile(peaks, 95))
        else:
            assert row["peak_norm_torque_median"] is None
    assert rows["mtnd", "damping=5.0"]["failed"] == 3
    names = {p.name for p in summary.figures}
    assert names == {"violation_vs_preview.png", "peak_torque_distribution.png"}
    assert all(p.stat().st_size > 0 for p in summary.figures + summary.files)
    assert "preview_steps=10" in summary.text() and (out / "summary.csv").is_file()


def test_summarize_cli_refuses_other_folders(tmp_path, capsys):
    from torquemin.cli import main

    assert main(["summarize", str(tmp_path)]) == 2
    assert "not a sweep results folder" in capsys.readouterr().err


def test_sweep_and_summarize_cli(tmp_path, capsys):
    from pathlib import Path

    from torquemin.cli import main

    smoke = Path(__file__).resolve().parents[1] / "studies" / "smoke.toml"
    out = tmp_path / "smoke"
    assert main(["sweep", str(smoke), "--out", str(out), "--workers", "0",
                 "--max-runs", "4"]) == 0
    assert "4 runs computed" in capsys.readouterr().out
    assert main(["summarize", str(out)]) == 0
    assert "mbp" in capsys.readouterr().out
    with pytest.raises(UserInputError):
        run_sweep(small(), out, workers=0)  # the smoke study's folder


def test_run_ids_and_fingerprints_stay_what_they_were():
    """A results folder resumes only while its study's fingerprint and run ids stay the
    same: these are studies/smoke.toml's and panda_reach.toml's as computed by the code
    before the study files had a [plant] table (a970558^), and by every commit since."""
    from torquemin.sweeps.study import load_study

    smoke = load_study(Path(__file__).parents[1] / "studies" / "smoke.toml")
    runs = smoke.runs()
    assert (smoke.fingerprint, runs[0].run_id, runs[-1].run_id) == (
        "1332e7ea2b9ca305", "750903ceab27f994", "bb5c9d1fc1751a73")
    pytest.importorskip("pinocchio")
    panda = load_study(Path(__file__).parents[1] / "studies" / "panda_reach.toml")
    first = next(iter(panda.indexed_runs()))[1]
    assert (panda.fingerprint, first.run_id) == ("e481764597468b96", "51c90cd71185aa3d")
