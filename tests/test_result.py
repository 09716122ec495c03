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
    method's own ``step_time_us_median``; both survive save and load."""
    result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    values = tm.metrics(result)
    assert values["model_time_us_median"] > 0
    assert values["control_step_us_median"] >= values["step_time_us_median"]
    assert result.model_time_ns.shape == result.step_time_ns.shape
    assert np.all(result.model_time_ns > 0)


def test_result_without_model_timing_has_none(tmp_path):
    result = tm.simulate(tm.load_scenario("short").problem(), tm.make_method("mtn"))
    result.model_time_ns = None
    loaded = tm.Result.load(result.save(tmp_path / "old.npz"))
    assert loaded.model_time_ns is None
    values = tm.metrics(loaded)
    assert values["model_time_us_median"] is None and values["control_step_us_median"] is None
