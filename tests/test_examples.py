"""The scripts in examples/ run as a user would run them and print what they say."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: Each example, the modules it needs and what its output must contain.
CASES = {
    "own_method.py": ((), ("mtn ", "minacc ", "max error")),
    "own_urdf_robot.py": (("pinocchio",), ("mtn ", "mtnd ", "mbpbr ")),
    "mujoco_plant.py": (("mujoco",), ("model ", "mujoco ", "realised")),
    "read_sweep.py": (("pyarrow",), ("8 runs in",)),
    # (one case of the docs' table, the quickest: 5 s)
    "binding_position_limits.py": ((), ("short inset 0.020 rad: past the box   -2.00 mrad"
                                        " on    0 steps",)),
}


def test_every_example_is_tested():
    assert {p.name for p in EXAMPLES.glob("*.py")} == set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_example_runs(name, tmp_path):
    needs, expected = CASES[name]
    for module in needs:
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{name} needs {module} (an extra of torquemin)")
    args = [sys.executable, str(EXAMPLES / name)]
    if name == "read_sweep.py":
        args.append(str(tmp_path / "smoke"))
    if name == "binding_position_limits.py":
        args += ["short", "0.02"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for text in expected:
        assert text in proc.stdout, proc.stdout
