"""Results: saving, loading, refusing foreign files, and keeping the steps of a run
that breaks down."""

import json

import numpy as np
import pytest

import torquemin as tm
from torquemin.errors import ResultFormatError
from torquemin.methods.base import Method
from torquemin.core.step import Step


def test_save_load_round_trip(tmp_path):
    r = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mbp"),
                    meta={"scenario": "short"})
    path = r.save(tmp_path / "r.npz")
    back = tm.Result.load(path)
    for name in ("t", "q", "qd", "qdd", "tau", "tau_future", "x", "status"):
        assert np.array_equal(getattr(back, name), getattr(r, name)), name
    assert back.meta["params"] == {"preview_steps": 100, "weight_current": 1.0,
                                   "weight_future": 1.0}
    assert tm.metrics(back) == tm.metrics(r)
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]  # no temporary left
    assert path.stat().st_mode & 0o044  # readable like any plain file


def test_foreign_and_old_files_are_refused(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ResultFormatError, match="not a torquemin result"):
        tm.Result.load(junk)
    old = tmp_path / "old.npz"
    np.savez(old, t=np.zeros(2), meta=np.array(json.dumps({"format_version": 0})))
    with pytest.raises(ResultFormatError, match="format 0"):
        tm.Result.load(old)


class Breaks(Method):
    """A method that returns NaN at its 5th step."""

    name = "breaks"
    description = "test"

    def __init__(self):
        super().__init__()
        self.calls = 0

    def reference_step(self, problem, snap, t):
        self.calls += 1
        inner = tm.make_method("mtn").step(problem, snap, t)
        if self.calls == 5:
            return Step(qdd=inner.qdd * np.nan, tau=inner.tau)
        return inner


def test_breakdown_keeps_the_steps_so_far_and_says_where():
    r = tm.simulate(tm.load_scenario("short").problem(), Breaks())
    assert r.steps == 4
    assert "t = 0.0040 s (step 4" in r.error
    assert tm.metrics(r)["error"] == r.error


def test_hold_extends_the_run_at_rest():
    s = tm.load_scenario("short")
    r = tm.simulate(s.problem(), tm.make_method("mtnd"), hold=0.2)
    assert r.steps == 634 + 200
    assert np.allclose(r.x_desired[-1], s.trajectory.end)


def test_control_step_timing_covers_snapshot_and_method():
    """``control_step_us_median`` (snapshot plus method, the same steps) is at least the
    method's own ``step_time_us_median`` (the snapshot timed on its own: the numpy
    path, where no kernel evaluates the model inside the step)."""
    from torquemin import kernels

    with kernels.reference_path():
        result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    assert result.meta["model_in_step"] is False
    values = tm.metrics(result)
    assert values["model_time_us_median"] > 0
    assert values["control_step_us_median"] >= values["step_time_us_median"]
    assert result.model_time_ns.shape == result.step_time_ns.shape
    assert np.all(result.model_time_ns > 0)


def test_result_without_model_timing_has_none(tmp_path):
    result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    result.model_time_ns = None
    result.meta.pop("model_in_step")  # as saved before either was recorded
    loaded = tm.Result.load(result.save(tmp_path / "old.npz"))
    assert loaded.model_time_ns is None
    values = tm.metrics(loaded)
    assert values["model_time_us_median"] is None and values["control_step_us_median"] is None


class Huge(Method):
    """A method whose steps are finite but enormous (qdd 1e160 rad/s^2, tau 1e150 N m):
    neither is a breakdown by itself."""

    name = "huge"
    description = "test"

    def reference_step(self, problem, snap, t):
        n = snap.q.size
        return Step(np.full(n, 1e160), np.full(n, 1e150))


def test_finite_but_enormous_steps_are_not_a_breakdown():
    """The finiteness test is a sum per array: a product of the two past 1.8e308 ends
    no run (a dot product of qdd and tau once did); a non-finite value does, with its
    line (test_breakdown_keeps_the_steps_so_far_and_says_where)."""
    problem = tm.load_scenario("short").problem()
    r = tm.simulate(problem, Huge())
    assert r.error is None and r.steps == 634


def test_recorded_reference_is_the_problems_at_every_step():
    """simulate takes the whole reference before its loop: the x_desired it records is
    problem.reference(t)[0] at every step, also for a Problem of the user's own."""
    import dataclasses

    from torquemin.core.problem import Problem

    class Offset(Problem):
        def reference(self, t):
            x, xd, xdd = super().reference(t)
            return x + 0.01, xd, xdd

    base = tm.load_scenario("short").problem()
    for problem in (base, Offset(**{f.name: getattr(base, f.name)
                                    for f in dataclasses.fields(base)})):
        r = tm.simulate(problem, tm.make_method("mtn"), hold=0.05)
        expected = np.array([problem.reference(t)[0] for t in r.t])
        assert np.array_equal(r.x_desired, expected), type(problem)


class WrongLength(Method):
    """A method whose qdd has one entry too few."""

    name = "wrong_length"
    description = "test"

    def reference_step(self, problem, snap, t):
        n = snap.q.size
        return Step(np.zeros(n - 1), np.zeros(n))


def test_a_step_of_the_wrong_shape_is_one_line_naming_the_method():
    """Checked on the first step: numpy would broadcast a length-1 qdd into the
    records, or fail deep in the plant."""
    from torquemin.errors import MethodError

    with pytest.raises(MethodError, match=r"'wrong_length' returned Step.qdd of shape "
                                          r"\(2,\); the robot has 3 joints"):
        tm.simulate(tm.load_scenario("short").problem(), WrongLength())
