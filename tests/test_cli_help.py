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


def test_every_option_help_is_shown_whole(capsys, monkeypatch):
    """No help text loses a part to rich's markup (``[default: 2e-3]`` vanished from
    ``optimal --help``): every option's help, as written, is in its command's help."""
    import typer.main

    from torquemin.cli import app

    monkeypatch.setenv("COLUMNS", "400")
    group = typer.main.get_command(app)
    checked = 0
    for name, command in group.commands.items():
        assert main([name, "--help"]) == 0
        shown = " ".join(capsys.readouterr().out.split())
        for param in command.params:
            text = getattr(param, "help", None)
            if getattr(param, "param_type_name", "") != "option" or not text:
                continue
            assert " ".join(text.replace("\\[", "[").split()) in shown, (name, param.name)
            checked += 1
    assert checked > 30
