"""The strictly typed packages type-check: mypy, with the ``[tool.mypy]`` settings of
pyproject.toml (every function annotated in core/, methods/, robots/ and plants/), finds
no error in them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import torquemin

api = pytest.importorskip("mypy.api", reason="mypy is not installed (pip install -e '.[test]')")

PACKAGE = Path(torquemin.__file__).parent
PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"
STRICT = ("core", "methods", "robots", "plants")


def test_strict_packages_type_check():
    if not PYPROJECT.is_file():
        pytest.skip(f"no pyproject.toml at {PYPROJECT} (tests run outside the source tree)")
    cache = PYPROJECT.parent / ".mypy_cache"
    args = ["--config-file", str(PYPROJECT), "--cache-dir", str(cache),
            "--no-error-summary", "--show-error-codes",
            *(str(PACKAGE / name) for name in STRICT)]
    stdout, stderr, status = api.run(args)
    assert status == 0 and not stdout.strip(), f"mypy found errors:\n{stdout}{stderr}"
