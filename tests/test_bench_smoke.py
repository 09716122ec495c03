"""The step-time benchmark runs (a few steps, no timing assertions) and writes JSON."""

import importlib.util
import json
from pathlib import Path

import torquemin as tm
from torquemin import kernels

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "step_time.py"


def test_step_time_benchmark_smoke(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("step_time", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "bench.json"
    assert bench.main(["--steps", "3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    printed = capsys.readouterr().out
    for robot, methods in data["robots"].items():
        assert set(methods) == set(tm.METHODS)
        for name, res in methods.items():
            assert res["default"]["samples"] == 3 and res["reference"]["samples"] == 3
            assert res["default"]["median_us"] > 0 and res["speedup_vs_reference"] > 0
            if res["compiled_step"]:  # only where a method has one (planar arms)
                assert kernels.AVAILABLE and tm.METHODS[name].has_compiled_step()
            assert f"| {robot} | {name} |" in printed
        assert "generic" in methods["ptr"] and methods["ptr"]["speedup_vs_generic"] > 0
    assert data["machine"]["cpus"] >= 1
