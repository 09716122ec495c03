"""MkDocs hooks: the reference pages that are generated from the code at build time.

A page asks for generated content with a marker line; the hook replaces it before the
Markdown is rendered, so the site always shows what the installed code says:

- ``<!-- torquemin:toml scenario -->`` / ``<!-- torquemin:toml study -->``: the TOML
  reference, from :mod:`torquemin.scenarios.keys` and :mod:`torquemin.sweeps.keys`
  (tests/test_keys.py holds those equal to the schema).
- ``<!-- torquemin:methods -->``: the table of registered methods with their parameters
  and defaults, from ``torquemin.METHODS``.
- ``<!-- torquemin:api PACKAGE -->``: one mkdocstrings block per public module of
  ``torquemin.PACKAGE``, and for a subpackage its docstring and then one block per
  module of it (a new module appears by itself).
- ``<!-- torquemin:cli -->``: every command of ``torquemin.cli.app`` with its usage, help
  and every argument and option, from the command objects typer builds (the same help
  records ``torquemin COMMAND --help`` prints). typer >= 0.20 vendors its own click, so
  click-based generators (mkdocs-click) no longer see typer's options.
"""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"
MARKER = re.compile(r"^<!-- torquemin:(\w+) ?([\w.]*) -->$", re.MULTILINE)


def on_config(config, **kwargs):
    if str(SRC) not in sys.path:
        sys.path.insert(0, str(SRC))
    return config


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def toml_reference(which: str) -> str:
    if which == "scenario":
        from torquemin.scenarios.keys import SCENARIO_TABLES as tables
    elif which == "study":
        from torquemin.sweeps.keys import STUDY_TABLES as tables
    else:
        raise ValueError(f"unknown TOML reference {which!r}")
    parts = []
    for table in tables:
        parts += [f"### {which.capitalize()}: {table.title}", "", table.description, "",
                  "| key | unit | default | allowed | meaning |",
                  "| --- | --- | --- | --- | --- |"]
        for k in table.keys:
            default = ("**required**" if k.default is None
                       else f"`{k.default}`" if k.default_toml is not None else k.default)
            parts.append(f"| `{k.name}` | {k.unit or '-'} | {_cell(default)} | "
                         f"{_cell(k.allowed)} | {_cell(k.description)} |")
        parts.append("")
    return "\n".join(parts)


def methods_table() -> str:
    from torquemin.methods import METHODS

    lines = ["| name | method | parameters (defaults) |", "| --- | --- | --- |"]
    for name, cls in METHODS.items():
        params = ", ".join(f"`{f.name}={f.default}`" for f in dataclasses.fields(cls.Params))
        lines.append(f"| `{name}` | {_cell(cls.description)} | {params or '-'} |")
    return "\n".join(lines)


def api_modules(package: str) -> str:
    folder = SRC / "torquemin" / package.replace(".", "/")
    # the package itself: its docstring only (its names are the modules' below)
    blocks = [f"::: torquemin.{package}", "    options:", "      members: false", ""]
    for path in sorted([*folder.glob("*.py"), *folder.glob("*/__init__.py")],
                       key=lambda p: p.parent.name if p.parent != folder else p.stem):
        if path.parent != folder and not path.parent.name.startswith("_"):
            # a subpackage: its docstring, then its modules
            name = f"{package}.{path.parent.name}"
            blocks += [f"::: torquemin.{name}", "    options:", "      members: false",
                       "      heading_level: 2", ""]
            blocks += [line for module in sorted(path.parent.glob("[!_]*.py")) for line in
                       (f"::: torquemin.{name}.{module.stem}", "    options:",
                        "      show_submodules: false", "      heading_level: 3", "")]
        elif path.parent == folder and not path.stem.startswith("_"):
            blocks += [f"::: torquemin.{package}.{path.stem}", "    options:",
                       "      show_submodules: false", "      heading_level: 2", ""]
    return "\n".join(blocks)


def _help(text: str) -> tuple[str, str]:
    """A help record's text without rich's escapes, and its trailing ``[...]`` notes
    (default, range, required) apart."""
    text = text.replace("\\[", "[")
    notes = re.findall(r"\s\s\[([^\]]*)\]$", text)
    if notes:
        text = text[: text.rindex("  [")]
    return text.strip(), notes[0] if notes else ""


def cli_reference() -> str:
    import typer

    from torquemin.cli import app

    group = typer.main.get_command(app)
    root = group.context_class(group, info_name="torquemin")
    parts = [(group.help or "").strip(), "", "Every command takes `--help`, which prints the "
             "same as its section here.", ""]
    for name in sorted(group.commands):
        command = group.commands[name]
        ctx = command.context_class(command, info_name=name, parent=root)
        parts += [f"## torquemin {name}", "", (command.help or "").strip(), "",
                  "```", command.get_usage(ctx).strip(), "```", ""]
        for kind, title in (("argument", "Arguments"), ("option", "Options")):
            rows = [(p, p.get_help_record(ctx)) for p in command.get_params(ctx)
                    if p.param_type_name == kind]
            rows = [(p, r) for p, r in rows if r]
            if not rows:
                continue
            parts += [f"**{title}**", "", "| name | meaning | default, range |",
                      "| --- | --- | --- |"]
            for _, (names, help_text) in rows:
                text, notes = _help(help_text)
                parts.append(f"| `{_cell(names)}` | {_cell(text)} | {_cell(notes) or '-'} |")
            parts.append("")
    return "\n".join(parts)


def _expand(match: re.Match) -> str:
    kind, arg = match.groups()
    if kind == "toml":
        return toml_reference(arg)
    if kind == "methods":
        return methods_table()
    if kind == "api":
        return api_modules(arg)
    if kind == "cli":
        return cli_reference()
    raise ValueError(f"unknown torquemin marker {match.group(0)!r}")


def on_page_markdown(markdown, page, config, files, **kwargs):
    return MARKER.sub(_expand, markdown)
