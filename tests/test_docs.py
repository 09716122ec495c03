"""The documentation site builds strictly, and its generated references are complete.

``mkdocs build --strict`` fails on a broken link or anchor, a page missing from the nav,
a snippet file that moved, or an API name (``::: torquemin.x``) that no longer exists.
The built pages are then checked against the code they document: every public name of
``import torquemin`` has an entry in the API reference, every command and option of the
CLI is on the CLI page, every described TOML key is on the TOML page.
"""

from __future__ import annotations

import html
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
needs_mkdocs = pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None
        for m in ("mkdocs", "material", "mkdocstrings_handlers")),
    reason="the docs extra is not installed (pip install -e '.[docs]')")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
                           "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


def ids(page: Path) -> set[str]:
    return set(re.findall(r'id="([^"]+)"', page.read_text()))


def text(page: Path) -> str:
    return html.unescape(re.sub(r"<[^>]+>", " ", page.read_text()))


@needs_mkdocs
def test_every_public_name_is_in_the_api_reference(site):
    import torquemin

    anchors = ids(site / "api" / "index.html")
    missing = []
    for name in torquemin.__all__:
        if name == "__version__":
            continue
        if isinstance(getattr(torquemin, name), type(torquemin)):  # a subpackage
            if not (site / "api" / f"{name}.html").exists():
                missing.append(name)
        elif not {f"torquemin.{name}", f"torquemin.{name}.{name}"} & anchors:
            missing.append(name)
    assert not missing


@needs_mkdocs
def test_every_module_of_the_documented_packages_has_a_section(site):
    for package in ("methods", "robots", "plants", "optimal", "sweeps", "scenarios"):
        anchors = ids(site / "api" / f"{package}.html")
        folder = ROOT / "src" / "torquemin" / package
        for path in [*folder.glob("*.py"), *folder.glob("[!_]*/*.py")]:
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":  # a subpackage (methods/mpc/): its own section
                parts = parts[:-1]
            if parts and not parts[-1].startswith("_"):
                assert f"torquemin.{package}.{'.'.join(parts)}" in anchors, path


@needs_mkdocs
def test_every_command_and_option_is_on_the_cli_page(site):
    import typer

    from torquemin.cli import app

    page = text(site / "cli.html")
    group = typer.main.get_command(app)
    assert len(group.commands) >= 10
    checked = 0
    for name, command in group.commands.items():
        section = page.split(f"torquemin {name}", 1)
        assert len(section) == 2, name
        for param in command.params:
            for opt in [*param.opts, *param.secondary_opts]:
                if param.param_type_name == "option":
                    assert re.search(rf"(^|[\s,]){re.escape(opt)}([\s,]|$)", page), (name, opt)
                    checked += 1
    assert checked >= 30


@needs_mkdocs
def test_every_described_key_is_on_the_toml_page(site):
    from torquemin.scenarios.keys import SCENARIO_TABLES
    from torquemin.sweeps.keys import STUDY_TABLES
    from torquemin.methods import METHODS

    page = text(site / "toml.html")
    for table in SCENARIO_TABLES + STUDY_TABLES:
        assert table.title in page, table.title
        for key in table.keys:
            assert f" {key.name} " in page, (table.title, key.name)
    for name in METHODS:
        assert f" {name} " in page, name


def test_every_figure_the_pages_show_is_drawn_by_make_figures():
    """Every image the README or a page shows is one that docs/make_figures.py draws (and
    is there), so none is pasted by hand."""
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import make_figures
    finally:
        sys.path.remove(str(ROOT / "docs"))
    drawn = (set(make_figures.FIGURES) | set(make_figures.ROBOT_FIGURES)
             | set(make_figures.STUDY_FIGURES))
    shown = 0
    for page in [ROOT / "README.md", *(ROOT / "docs").rglob("*.md")]:
        for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", page.read_text()):
            path = (page.parent / image).resolve()
            assert path.parent == make_figures.OUT and path.name in drawn, (page, image)
            assert path.exists(), (page, image)
            shown += 1
    assert shown >= len(make_figures.FIGURES)


def test_the_tutorial_files_load(tmp_path, monkeypatch):
    """The scenario and the study of the tutorial are valid files as written."""
    import tomllib

    from torquemin.scenarios import load_scenario
    from torquemin.sweeps.study import study_from_dict

    page = (ROOT / "docs" / "getting-started.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", page, re.S)
    scenario = next(b for b in blocks if 'name = "my_reach"' in b)
    study = next(b for b in blocks if 'name = "my_study"' in b)
    (tmp_path / "my_reach.toml").write_text(scenario)
    monkeypatch.chdir(tmp_path)
    loaded = load_scenario("my_reach.toml")
    assert loaded.robot.n_joints == 4 and loaded.hold > 0
    runs = study_from_dict(tomllib.loads(study), "my_study").runs()
    assert len(runs) == 33  # what the tutorial says: (10 random + 1 scenario) x 3 settings
