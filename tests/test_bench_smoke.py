"""The step-time benchmark runs (a few steps, no timing assertions) and writes JSON.

Every method runs on the report's arm; on a URDF robot every method but ``mpc``, whose
cold start (each quick state starts a new plan) takes seconds per step there."""

import importlib.util
import json
from pathlib import Path

import pytest

import torquemin as tm
from torquemin import kernels

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "step_time.py"


def load_bench():
    spec = importlib.util.spec_from_file_location("step_time", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def check(data, printed, names):
    for robot, methods in data["robots"].items():
        assert set(methods) == set(names)
        for name, res in methods.items():
            assert res["default"]["samples"] == 3 and res["reference"]["samples"] == 3
            assert res["default"]["median_us"] > 0 and res["speedup_vs_reference"] > 0
            assert res["control"]["median_us"] >= res["model"]["median_us"]
            if res["compiled_step"]:  # only where a method has one
                assert kernels.AVAILABLE and tm.METHODS[name].has_compiled_step()
            assert f"| {robot} | {name} |" in printed
        if "ptr" in methods:
            assert "generic" in methods["ptr"] and methods["ptr"]["speedup_vs_generic"] > 0
    assert data["machine"]["cpus"] >= 1


def test_step_time_benchmark_smoke(tmp_path, capsys):
    bench = load_bench()
    out = tmp_path / "bench.json"
    assert bench.main(["--steps", "3", "--json", str(out)] + ["--scenarios", "long"]) == 0
    data = json.loads(out.read_text())
    assert list(data["scenarios"].values()) == ["long"]
    check(data, capsys.readouterr().out, tm.METHODS)


def test_step_time_benchmark_on_a_urdf_robot(tmp_path, capsys):
    pytest.importorskip("pinocchio")
    bench = load_bench()
    out = tmp_path / "bench.json"
    names = [name for name in tm.METHODS if name != "mpc"]
    assert bench.main(["--steps", "3", "--json", str(out), "--scenarios", "panda_line",
                       "--methods", *names]) == 0
    check(json.loads(out.read_text()), capsys.readouterr().out, names)
