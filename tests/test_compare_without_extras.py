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
