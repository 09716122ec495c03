"""The README stays a three-minute read that is true: short, with the two quick-start
commands, links that resolve, the table of every registered method, and a Python
example that runs and prints what the README says it prints."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
MAX_LINES = 150


def section(title: str) -> str:
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", README, re.S | re.M)
    assert match, f"README has no section '## {title}'"
    return match.group(1)


def test_readme_is_short():
    assert len(README.splitlines()) <= MAX_LINES


def test_quick_start_has_exactly_the_two_commands():
    commands = [line.strip() for line in section("Quick start").splitlines()
                if line.startswith("    ")]
    assert commands == ["make run", "make test"]


def test_quick_start_commands_are_make_targets():
    makefile = (ROOT / "Makefile").read_text()
    for target in ("run", "test", "docs"):
        assert re.search(rf"^{target}:", makefile, re.M), target


def test_every_relative_link_resolves():
    links = re.findall(r"\]\(([^)\s]+)\)", README)
    relative = [link for link in links if not re.match(r"[a-z]+:", link)]
    assert relative, "README links nowhere"
    for link in relative:
        target = link.split("#", 1)[0]
        assert target and (ROOT / target).exists(), link


def test_the_methods_table_lists_every_registered_method():
    from torquemin.methods import METHODS

    rows = re.findall(r"^\| `(\w+)` \|", section("The methods"), re.M)
    assert rows == list(METHODS)


def test_the_python_example_runs_and_prints_what_the_readme_says(tmp_path):
    code = re.search(r"## In Python\n\n```python\n(.*?)```", README, re.S).group(1)
    assert len(code.strip().splitlines()) <= 10
    env = {"PYTHONPATH": str(ROOT / "src"), "OPENBLAS_NUM_THREADS": "1",
           "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for line in out.stdout.splitlines():
        assert f"`{line}`" in README, line
    assert (tmp_path / "long_mbpbr.npz").exists()
