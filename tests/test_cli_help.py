"""Help texts and error messages: names shown as the usage line shows them; square
brackets that rich would read as markup are shown as written."""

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


def test_summarize_error_names_the_argument_as_its_usage_line_does(tmp_path, capsys,
                                                                   monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")
    assert main(["summarize", "--help"]) == 0
    assert "FOLDER" in capsys.readouterr().out
    assert main(["summarize", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: FOLDER: ")
