"""MuJoCo as an independent plant: the same robot as the methods' model, the same
torques as the model's own integration, and the tracking it achieves."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import torquemin as tm  # noqa: E402
from torquemin.cli import main  # noqa: E402
from torquemin.errors import UserInputError  # noqa: E402
from torquemin.plants import make_plant  # noqa: E402
from torquemin.plants.mujoco import MujocoPlant  # noqa: E402
from torquemin.robots.planar import PlanarArm, report_arm  # noqa: E402

CLOSED_FORMS = ("mtn", "mtnb", "mbp", "mtnd", "mbpd")
TRACKED = ("mtn", "mbp", "mtnd", "mbpd")


def relative_torque_difference(a, b):
    """max |tau_a - tau_b| over max |tau_b|, over the common steps."""
    k = min(a.steps, b.steps)
    return float(np.abs(a.tau[:k] - b.tau[:k]).max() / np.abs(b.tau[:k]).max())


def check_same_dynamics(robot, plant, rng, count=4):
    n = robot.n_joints
    for _ in range(count):
        q, qd, tau = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.normal(size=n)
        s = robot.snapshot(q, qd)
        scale = max(1.0, np.abs(s.M).max())
        np.testing.assert_allclose(plant.inertia(q), s.M, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(plant.bias(q, qd), s.n, rtol=0,
                                   atol=1e-9 * max(1.0, np.abs(s.n).max()))
        np.testing.assert_allclose(plant.acceleration(q, qd, tau),
                                   np.linalg.solve(s.M, tau - s.n), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("gravity", [(0.0, 0.0), (3.0, -9.81)])
def test_generated_mjcf_is_the_analytic_arm(rng, gravity):
    arm = PlanarArm(link_lengths=[0.5, 0.4, 0.3, 0.2], link_masses=[4, 3, 2, 1],
                    link_com=[0.2, 0.1, 0.15, 0.05], link_inertia=[0.1, 0.05, 0.02, 0.01],
                    torque_limits=[30, 15, 6, 2], q0=[0.5, -1.0, -0.5, -0.5], gravity=gravity)
    check_same_dynamics(arm, MujocoPlant(arm, 0.001), rng)
    check_same_dynamics(report_arm(), MujocoPlant(report_arm(), 0.001), rng)


def test_mujoco_reads_the_same_urdf_as_pinocchio(rng):
    pytest.importorskip("pinocchio")
    from torquemin.robots.pinocchio import installed_robot

    for name in ("panda", "ur5"):
        robot = installed_robot(name)
        check_same_dynamics(robot, MujocoPlant(robot, 0.001), rng)


@pytest.mark.parametrize("scenario", ["short", "long"])
def test_eq9_integrator_gives_the_model_plant_torques(scenario):
    """With MuJoCo's forward dynamics integrated by eq. 9, only the model differs from
    the default plant, and it is the same robot: the torque profiles agree to
    rounding (1e-9 relative)."""
    loaded = tm.load_scenario(scenario)
    methods = CLOSED_FORMS if scenario == "short" else ("mtn", "mbpd")
    for method in methods:
        model = tm.simulate(loaded.problem(), tm.make_method(method))
        plant = MujocoPlant(loaded.robot, loaded.dt, "eq9")
        real = tm.simulate(loaded.problem(), tm.make_method(method), plant=plant)
        assert real.steps == model.steps
        assert relative_torque_difference(real, model) < 1e-9, method
        assert tm.metrics(real)["max_acceleration_mismatch"] < 1e-8


# MuJoCo's RK4 holds the torque over the step (the continuous robot under a zero-order
# hold); eq. 9 holds the acceleration. Their difference is the first-order
# discretisation error of eq. 9, ~ Ts / 2 times the rate of change of qdd, so halving
# Ts halves it (test below). On `short` it is below 1e-3 of the peak torque at
# Ts = 1 ms; on `long` the methods' end-of-motion whip (report) amplifies every
# perturbation, by ~25 for MTN. Tolerances: 3e-3 and 3e-2 of the peak torque.
RK4_TOLERANCE = {"short": 3e-3, "long": 3e-2}


@pytest.mark.parametrize("scenario", ["short", "long"])
def test_rk4_plant_gives_the_same_torques_and_tracks(scenario):
    loaded = tm.load_scenario(scenario)
    for method in TRACKED:
        model = tm.simulate(loaded.problem(), tm.make_method(method))
        real = tm.simulate(loaded.problem(), tm.make_method(method),
                           plant=MujocoPlant(loaded.robot, loaded.dt, "rk4"))
        assert real.error is None and real.steps == model.steps
        assert relative_torque_difference(real, model) < RK4_TOLERANCE[scenario], method
        values = tm.metrics(real)
        assert values["max_tracking_error"] < 2e-3, method
        assert values["plant"] == "mujoco"
        mismatch = np.linalg.norm(real.qdd_realised - real.qdd, axis=1)
        assert values["max_acceleration_mismatch"] == pytest.approx(mismatch.max())
        assert mismatch.max() > 0  # a real integrator difference, not the same numbers


def test_rk4_difference_is_first_order_in_the_step():
    loaded = tm.load_scenario("short")
    diffs = []
    for dt in (1e-3, 5e-4):
        problem = dataclasses.replace(loaded.problem(), dt=dt)
        model = tm.simulate(problem, tm.make_method("mtn"))
        real = tm.simulate(problem, tm.make_method("mtn"), plant=MujocoPlant(loaded.robot, dt))
        diffs.append(relative_torque_difference(real, model))
    assert 1.8 < diffs[0] / diffs[1] < 2.2, diffs


def test_realised_acceleration_survives_save_and_load(tmp_path):
    from torquemin.scenarios.run import run_scenario

    result = run_scenario("short", "mtn", plant="mujoco")
    assert result.meta["plant"] == "mujoco" and result.meta["plant_integrator"] == "rk4"
    back = tm.Result.load(result.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.qdd_realised, result.qdd_realised)
    assert tm.metrics(back) == tm.metrics(result)
    model = run_scenario("short", "mtn")
    assert model.qdd_realised is None and tm.metrics(model)["max_acceleration_mismatch"] is None


def test_scenario_plant_section_and_cli(tmp_path, capsys):
    from torquemin.scenarios import _packaged

    body = _packaged()["short"].read_text() + '\n[plant]\nkind = "mujoco"\nintegrator = "euler"\n'
    path = tmp_path / "short_mujoco.toml"
    path.write_text(body)
    loaded = tm.load_scenario(path)
    assert loaded.plant == "mujoco" and loaded.plant_options == {"integrator": "euler"}
    assert main(["run", "-s", str(path), "-m", "mtnd", "--json"]) == 0
    values = json.loads(capsys.readouterr().out)
    assert values["plant"] == "mujoco" and values["max_acceleration_mismatch"] > 0
    assert main(["run", "-s", str(path), "-m", "mtnd", "--json", "--plant", "model"]) == 0
    values = json.loads(capsys.readouterr().out)
    assert values["plant"] == "euler" and values["max_acceleration_mismatch"] is None
    assert main(["run", "-s", "short", "-m", "mtn", "--plant", "gazebo"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plant" in err and "mujoco" in err
    path.write_text(body.replace('"euler"', '"verlet"'))
    assert main(["run", "-s", str(path), "-m", "mtn"]) == 2
    assert "plant.integrator" in capsys.readouterr().err


def test_missing_mujoco_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now fails
    with pytest.raises(UserInputError, match=r"torquemin\[mujoco\]"):
        make_plant("mujoco", report_arm(), 0.001)


# ---------------------------------------------------------------- a study's [plant]
def plant_study(plant=None, **motions):
    """A two-motion study of the report arm (mtn), on ``plant`` (a ``[plant]`` table)."""
    from study_tables import CONTROL, MOTIONS, ROBOT

    from torquemin.sweeps.study import study_from_dict

    data = {"name": "plant", "seed": 5, "robot": ROBOT,
            "motions": dict(MOTIONS, count=2, **motions), "control": dict(CONTROL),
            "methods": [{"name": "mtn"}]}
    if plant is not None:
        data["plant"] = plant
    return study_from_dict(data, name="plant")


def test_a_study_runs_every_motion_on_its_plant(tmp_path):
    """``[plant] kind = "mujoco"``: every run is simulated by MuJoCo (its result says
    so), the motions are the model study's, the run ids and the fingerprint differ (a
    folder holds one plant), and the model study keeps its ids."""
    from torquemin.sweeps.sweep import execute_run, load_table, run_sweep, task_of

    model, on_mujoco = plant_study(), plant_study({"kind": "mujoco", "integrator": "rk4"})
    assert plant_study({"kind": "model"}).runs()[0].run_id == model.runs()[0].run_id
    assert on_mujoco.fingerprint != model.fingerprint
    for a, b in zip(model.runs(), on_mujoco.runs()):
        assert a.run_id != b.run_id
        assert a.motion.q0 == b.motion.q0 and a.motion.displacement == b.motion.displacement
        assert a.motion.plant is None
        assert b.motion.plant == {"kind": "mujoco", "integrator": "rk4"}
    run = on_mujoco.runs()[0]
    out = execute_run(task_of(run, on_mujoco, keep_series=True))
    assert out["result"].meta["plant"] == "mujoco" and out["row"]["error"] is None
    # the sweep's rows: MuJoCo's runs track like the model's, not to the bit
    run_sweep(model, tmp_path / "model", workers=0, progress=False)
    run_sweep(on_mujoco, tmp_path / "mujoco", workers=0, progress=False)
    a = sorted(load_table(tmp_path / "model").to_pylist(), key=lambda r: r["motion_id"])
    b = sorted(load_table(tmp_path / "mujoco").to_pylist(), key=lambda r: r["motion_id"])
    assert len(a) == len(b) == 2
    for x, y in zip(a, b):
        assert y["plant"] == "mujoco" != x["plant"]  # the model plant is "euler" (eq. 9)
        assert x["max_tracking_error"] != y["max_tracking_error"]
        assert abs(x["max_tracking_error"] - y["max_tracking_error"]) < 1e-3  # [m]


@pytest.mark.parametrize("plant, field", [
    ({"kind": "gazebo"}, "plant.kind"),
    ({"kind": "model", "integrator": "rk4"}, "plant.integrator"),
    ({"kind": "mujoco", "integrator": "verlet"}, "plant.integrator"),
    ({"kind": "mujoco", "colour": "red"}, "[plant]"),
])
def test_a_bad_study_plant_is_refused_on_load(plant, field):
    from torquemin.sweeps.study import StudyError

    with pytest.raises(StudyError) as info:
        plant_study(plant)
    assert field in str(info.value) and "\n" not in str(info.value)


def test_sweep_plant_option_replaces_the_studys_plant(tmp_path, capsys):
    """``torquemin sweep --plant mujoco`` runs a model study on MuJoCo (its rows say
    so), ``--plant model`` a MuJoCo study on the model plant (its fingerprint is then
    the model study's), and an unknown plant is one line, exit 2."""
    from study_tables import CONTROL, MOTIONS, ROBOT

    from torquemin.sweeps.study import load_study
    from torquemin.sweeps.sweep import load_table

    def table(name, value):
        inner = ", ".join(f"{k} = {json.dumps(v)}" for k, v in value.items())
        return f"{name} = {{ {inner} }}\n"

    text = ('name = "plant"\nseed = 5\n' + table("robot", ROBOT)
            + table("motions", dict(MOTIONS, count=1)) + table("control", CONTROL)
            + '[[methods]]\nname = "mtn"\n')
    model, mujoco_file = tmp_path / "model.toml", tmp_path / "mujoco.toml"
    model.write_text(text)
    mujoco_file.write_text(text.replace("[[methods]]", 'plant = { kind = "mujoco" }\n[[methods]]'))
    assert (load_study(mujoco_file, plant="model").fingerprint
            == load_study(model).fingerprint != load_study(mujoco_file).fingerprint)
    assert load_study(model, plant="mujoco").fingerprint == load_study(mujoco_file).fingerprint
    out = tmp_path / "out"
    assert main(["sweep", str(model), "--plant", "mujoco", "--out", str(out),
                 "--workers", "0"]) == 0
    assert [r["plant"] for r in load_table(out).to_pylist()] == ["mujoco"]
    capsys.readouterr()
    assert main(["sweep", str(model), "--plant", "gazebo", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --plant") and "\n" not in err


def test_the_plant_is_one_for_every_motion_and_checked_on_load(tmp_path, monkeypatch):
    """A listed scenario runs on the study's plant; one whose own [plant] differs is
    refused; leaving MuJoCo's default integrator out is writing it; a MuJoCo that cannot
    be imported is refused when the study loads; ``--plant`` keeps the file's integrator
    for the same kind and still checks the file's own table; resuming a folder on
    another plant says so."""
    from torquemin.errors import UserInputError as InputError
    from torquemin.sweeps.study import StudyError, load_study
    from torquemin.sweeps.sweep import run_sweep

    on_mujoco = plant_study({"kind": "mujoco"}, scenarios=["short"])
    assert all(m.plant == {"kind": "mujoco", "integrator": "rk4"} for m in on_mujoco.motions)
    assert ([r.run_id for r in on_mujoco.runs()]
            == [r.run_id for r in plant_study({"kind": "mujoco", "integrator": "rk4"},
                                              scenarios=["short"]).runs()])
    scenario = tmp_path / "short_mujoco.toml"
    scenario.write_text((Path(tm.__file__).parent / "scenarios" / "short.toml").read_text()
                        + '\n[plant]\nkind = "mujoco"\n')
    with pytest.raises(StudyError) as info:
        plant_study(None, scenarios=[str(scenario)])
    assert str(info.value).startswith("motions.scenarios:") and "own [plant]" in str(info.value)
    assert plant_study({"kind": "mujoco"}, scenarios=[str(scenario)]).run_count == 3

    def missing():
        raise InputError("the MuJoCo plant needs mujoco: pip install torquemin[mujoco]",
                         field="plant")

    with monkeypatch.context() as patch:
        patch.setattr("torquemin.plants.mujoco.import_mujoco", missing)
        with pytest.raises(StudyError) as info:
            plant_study({"kind": "mujoco"})
        assert str(info.value).startswith("plant:") and "\n" not in str(info.value)

    from study_tables import CONTROL, MOTIONS, ROBOT

    def study_file(name, plant_line):
        path = tmp_path / f"{name}.toml"
        inline = lambda table: "{ " + ", ".join(  # noqa: E731
            f"{k} = {json.dumps(v)}" for k, v in table.items()) + " }"
        path.write_text(f'name = "p"\nseed = 5\nrobot = {inline(ROBOT)}\n'
                        f'motions = {inline(dict(MOTIONS, count=1))}\n'
                        f'control = {inline(CONTROL)}\n{plant_line}\n'
                        '[[methods]]\nname = "mtn"\n')
        return path

    euler = study_file("euler", 'plant = { kind = "mujoco", integrator = "euler" }')
    assert load_study(euler, plant="mujoco").motions[0].plant["integrator"] == "euler"
    assert load_study(euler, plant="model").motions[0].plant is None
    bad = study_file("bad", 'plant = { kind = "mujoco", integrator = "verlet" }')
    with pytest.raises(StudyError, match="plant.integrator"):
        load_study(bad, plant="model")
    out = tmp_path / "out"
    run_sweep(load_study(euler, plant="model"), out, workers=0, progress=False)
    with pytest.raises(InputError, match="swept on the model plant, this on the mujoco"):
        run_sweep(load_study(euler), out, workers=0, progress=False)


def test_a_3d_study_with_per_axis_gains_loads_on_mujoco():
    """The plant is checked with the control step alone: a position task's three gains
    (a list) do not get in the way."""
    import tomllib

    from torquemin.sweeps.study import load_study, study_from_dict

    pytest.importorskip("pinocchio")
    path = Path(__file__).parents[1] / "studies" / "panda_reach.toml"
    data = tomllib.loads(path.read_text())
    data["motions"]["count"] = 1
    data["control"]["kp"] = [10.0, 10.0, 12.0]
    data["plant"] = {"kind": "mujoco"}
    study = study_from_dict(data, name="panda_reach")
    assert study.motions[0].plant == {"kind": "mujoco", "integrator": "rk4"}
    assert load_study(path, plant="mujoco").fingerprint != load_study(path).fingerprint
