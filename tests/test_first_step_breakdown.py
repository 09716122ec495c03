"""A run that breaks down at its very first step (no steps to measure): the CLI says
where in one line, compare keeps the other methods, a sweep row keeps the message."""

from __future__ import annotations

import numpy as np
import pytest

from torquemin.cli import main
from torquemin.methods import registry
from torquemin.methods.mtn import MTND


class BreaksAtOnce(MTND):
    """MTND whose first step meets a singular matrix (a stand-in for a breakdown)."""

    def step(self, problem, snap, t):
        raise np.linalg.LinAlgError("singular matrix on purpose")


def test_run_breaking_at_the_first_step_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(registry.METHODS, "mtnd", BreaksAtOnce)
    assert main(["run", "-s", "short", "-m", "mtnd"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert err.startswith("error: numerical breakdown at t = 0.0000 s (step 0 of")


def test_compare_keeps_the_other_methods(monkeypatch, capsys):
    monkeypatch.setitem(registry.METHODS, "mtnd", BreaksAtOnce)
    monkeypatch.setattr(registry, "METHODS", {k: registry.METHODS[k]
                                              for k in ("mtn", "mtnd", "mtnb")})
    import torquemin.methods as methods_pkg
    monkeypatch.setattr(methods_pkg, "METHODS", registry.METHODS)
    assert main(["compare", "-s", "short"]) == 0
    out, err = capsys.readouterr()
    assert "mtn" in out and "mtnb" in out
    assert "mtnd: numerical breakdown at t = 0.0000 s" in err


def test_sweep_row_keeps_the_breakdown_message(tmp_path, monkeypatch):
    pytest.importorskip("pyarrow")
    from torquemin.sweeps.study import study_from_dict
    from torquemin.sweeps.sweep import load_table, run_sweep

    robot = {"kind": "planar", "link_lengths": [1.0, 1.0, 1.0],
             "link_masses": [10.0, 10.0, 10.0], "gravity": [0.0, 0.0],
             "torque_limits": [54.0, 24.0, 6.0], "q0_deg": [-45.0, 135.0, -135.0]}
    study = study_from_dict({
        "name": "breaks", "seed": 1, "robot": robot,
        "motions": {"count": 1, "length": [0.03, 0.05], "acceleration": [2.0, 3.0]},
        "control": {"dt": 0.002, "kp": 10.0, "kd": 1.0},
        "methods": [{"name": "mtn"}, {"name": "mtnd"}]}, name="breaks")
    monkeypatch.setitem(registry.METHODS, "mtnd", BreaksAtOnce)
    run_sweep(study, tmp_path / "out", workers=0, progress=False)
    rows = {row["method"]: row for row in load_table(tmp_path / "out").to_pylist()}
    assert rows["mtn"]["outcome"] == "ok"
    assert "numerical breakdown at t = 0.0000 s" in rows["mtnd"]["error"]
