"""`torquemin compare` on an install without an optional extra: the methods that need
it are skipped with the fix named, the others are compared."""

from __future__ import annotations

import sys

from torquemin.cli import main
from torquemin.methods import registry


def test_compare_skips_methods_whose_extra_is_missing(monkeypatch, capsys):
    import torquemin.methods as methods_pkg

    subset = {k: registry.METHODS[k] for k in ("mtn", "mbpb")}
    monkeypatch.setattr(registry, "METHODS", subset)
    monkeypatch.setattr(methods_pkg, "METHODS", subset)
    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp now fails
    assert main(["compare", "-s", "short"]) == 0
    out, err = capsys.readouterr()
    assert "mtn" in out and "mbpb" not in out
    assert "mbpb skipped:" in err and "pip install torquemin[qp]" in err


def test_compare_with_nothing_runnable_is_one_error(monkeypatch, capsys):
    import torquemin.methods as methods_pkg

    subset = {"mbpb": registry.METHODS["mbpb"]}
    monkeypatch.setattr(registry, "METHODS", subset)
    monkeypatch.setattr(methods_pkg, "METHODS", subset)
    monkeypatch.setitem(sys.modules, "daqp", None)
    assert main(["compare", "-s", "short"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: method:") and "\n" not in err


def test_mpc_without_clarabel_is_refused_before_its_first_step(monkeypatch, capsys):
    """``mpc`` checks DAQP's answers to its relaxed QPs with Clarabel (the ``qp``
    extra): without it, the run is refused at its start with the fix named, not stopped
    at the first relaxed QP that needs the check; on both paths."""
    import pytest

    pytest.importorskip("daqp")
    from torquemin import kernels, load_scenario, make_method, simulate
    from torquemin.errors import MissingDependency

    monkeypatch.setitem(sys.modules, "clarabel", None)  # import clarabel now fails
    problem = load_scenario("short").problem()
    for reference in (False, True):
        method = make_method("mpc")
        with pytest.raises(MissingDependency, match=r"pip install torquemin\[qp\]"):
            if reference:
                with kernels.reference_path():
                    simulate(problem, method)
            else:
                simulate(problem, method)
    assert main(["run", "-s", "short", "-m", "mpc"]) == 2
    err = capsys.readouterr().err.strip()
    assert "clarabel" in err and "pip install torquemin[qp]" in err and "\n" not in err
