"""Help texts: square brackets that rich would read as markup are shown as written."""

import pytest

from torquemin.cli import main


@pytest.mark.parametrize("command, text", [
    ("run", "the scenario's [plant] table"),
    ("compare", "the scenario's [plant] table"),
    ("reproduce", "torquemin[optimal]"),
])
def test_help_keeps_bracketed_names(command, text, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")
    assert main([command, "--help"]) == 0
    assert text in " ".join(capsys.readouterr().out.split())
