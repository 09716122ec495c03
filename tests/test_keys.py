"""The described keys (scenarios/keys.py, sweeps/keys.py) against the schema they describe.

A key the schema accepts but the description lacks (or the reverse) fails here, so the
TOML reference the documentation renders cannot drift from what a file may contain.
Where the schema keeps its allowed set inline, the set is read from the schema's own
"unknown key ...; allowed: ..." error, which is what a user sees.
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest

from torquemin.errors import UserInputError
from torquemin.plants import PLANTS
from torquemin.plants.mujoco import INTEGRATORS
from torquemin.robots.pinocchio import INSTALLED, TASKS
from torquemin.scenarios import keys as scenario_keys
from torquemin.scenarios.schema import ROBOT_KINDS, TRAJECTORY_KEYS, scenario_from_dict
from torquemin.sweeps import keys as study_keys
from torquemin.sweeps.study import MOTION_KEYS, PROFILES, TOP_KEYS, study_from_dict

UNKNOWN = "zz_not_a_key"

SCENARIO = {
    "name": "probe",
    "robot": {"kind": "planar", "link_lengths": [1.0, 1.0, 1.0],
              "link_masses": [10.0, 10.0, 10.0], "torque_limits": [54.0, 24.0, 6.0],
              "q0_deg": [-45.0, 135.0, -135.0]},
    "trajectory": {"kind": "bang_bang_line", "displacement": [0.2, 0.2],
                   "acceleration": [2.0, 2.0]},
    "control": {"dt": 0.001, "kp": 10.0, "kd": 1.0},
}

STUDY = {
    "name": "probe",
    "robot": copy.deepcopy(SCENARIO["robot"]),
    "motions": {"count": 2, "length": [0.05, 0.2], "acceleration": [1.0, 2.0],
                "scenarios": ["short"]},
    "methods": [{"name": "mtn"}],
}


def allowed_from_error(build, data: dict, table: str | None) -> set[str]:
    """The allowed set of ``table`` (None: the top level) as the schema states it."""
    data = copy.deepcopy(data)
    (data.setdefault(table, {}) if table else data)[UNKNOWN] = 1
    with pytest.raises(UserInputError) as info:
        build(data)
    message = str(info.value)
    assert UNKNOWN in message, message
    listed = message.split("allowed:", 1)[1]
    return {re.sub(r"[\[\]]", "", word).strip() for word in listed.split(",")}


def build_scenario(data):
    return scenario_from_dict(data, "probe")


def build_study(data):
    return study_from_dict(data, "probe")


def test_scenario_tables_equal_the_schema():
    assert scenario_keys.TOP.key_names == allowed_from_error(build_scenario, SCENARIO, None)
    assert set(scenario_keys.ROBOT_TABLES) == set(ROBOT_KINDS)
    for kind, (_, allowed) in ROBOT_KINDS.items():
        assert scenario_keys.ROBOT_TABLES[kind].key_names == allowed, kind
    assert scenario_keys.TRAJECTORY.key_names == TRAJECTORY_KEYS
    assert scenario_keys.CONTROL.key_names == allowed_from_error(build_scenario, SCENARIO,
                                                                 "control")
    assert scenario_keys.PLANT.key_names == allowed_from_error(build_scenario, SCENARIO,
                                                               "plant")


def test_study_tables_equal_the_schema():
    assert study_keys.STUDY_TOP.key_names == TOP_KEYS
    assert study_keys.MOTIONS.key_names == MOTION_KEYS
    assert study_keys.STUDY_CONTROL.key_names == allowed_from_error(build_study, STUDY,
                                                                    "control")
    assert study_keys.STUDY_PLANT.key_names == allowed_from_error(build_study, STUDY,
                                                                  "plant")


def key(table, name):
    return next(k for k in table.keys if k.name == name)


def test_allowed_values_name_every_choice_of_the_code():
    for kind in ROBOT_KINDS:
        assert f'"{kind}"' in key(scenario_keys.ROBOT_PLANAR, "kind").allowed
    for name in INSTALLED:
        assert name in key(scenario_keys.ROBOT_URDF, "robot").allowed
    for task in TASKS:
        assert f'"{task}"' in key(scenario_keys.ROBOT_URDF, "task").allowed
    for plant in PLANTS:
        assert f'"{plant}"' in key(scenario_keys.PLANT, "kind").allowed
    for integrator in INTEGRATORS:
        assert f'"{integrator}"' in key(scenario_keys.PLANT, "integrator").allowed
    assert f'"{INTEGRATORS[0]}"' in key(scenario_keys.PLANT, "integrator").default
    for profile in PROFILES:
        assert f'"{profile}"' in key(scenario_keys.TRAJECTORY, "kind").allowed
        assert f'"{profile}"' in key(study_keys.MOTIONS, "profile").allowed


def every_key(tables):
    for table in tables:
        for k in table.keys:
            yield table, k


def test_every_key_has_a_description_and_a_unit_field():
    for table, k in every_key(scenario_keys.SCENARIO_TABLES + study_keys.STUDY_TABLES):
        assert k.description and k.allowed, (table.title, k.name)
        assert k.default is None or k.default, (table.title, k.name)


def set_key(data: dict, table: str, name: str, value):
    data = copy.deepcopy(data)
    target = data.setdefault(table, {}) if table else data
    if value is None:
        target.pop(name, None)
    else:
        target[name] = value
    return data


def toml_value(text: str):
    import tomllib
    return tomllib.loads(f"v = {text}")["v"]


def scenario_fingerprint(s) -> tuple:
    snap = s.robot.snapshot(s.robot.q0, np.zeros(s.robot.n_joints))
    return (s.name, s.description, s.dt, s.kp.tolist(), s.kd.tolist(), s.hold, s.plant,
            s.plant_options, s.trajectory.duration, np.asarray(s.trajectory.start).tolist(),
            snap.M.tolist(), snap.g.tolist(), snap.J.tolist(), snap.x.tolist())


@pytest.mark.parametrize("table,k", [
    (t, k) for t, k in every_key(scenario_keys.SCENARIO_TABLES)
    if k.default_toml is not None and t.variant != "urdf"], ids=lambda v: getattr(v, "name", ""))
def test_scenario_default_is_what_leaving_the_key_out_does(table, k):
    without = set_key(SCENARIO, table.name, k.name, None)
    with_default = set_key(SCENARIO, table.name, k.name, toml_value(k.default_toml))
    assert (scenario_fingerprint(build_scenario(without))
            == scenario_fingerprint(build_scenario(with_default)))


@pytest.mark.parametrize("table,k", [
    (t, k) for t, k in every_key(study_keys.STUDY_TABLES) if k.default_toml is not None],
    ids=lambda v: getattr(v, "name", ""))
def test_study_default_is_what_leaving_the_key_out_does(table, k):
    without = build_study(set_key(STUDY, table.name, k.name, None))
    with_default = build_study(set_key(STUDY, table.name, k.name, toml_value(k.default_toml)))
    assert (without.description, without.seed, without.fingerprint,
            [r.run_id for r in without.runs()]) == (
        with_default.description, with_default.seed, with_default.fingerprint,
        [r.run_id for r in with_default.runs()])


def test_urdf_defaults_are_what_leaving_the_key_out_does():
    pytest.importorskip("pinocchio")
    from torquemin.errors import MissingDependency
    from torquemin.scenarios.schema import build_urdf
    base = {"kind": "urdf", "robot": "panda"}
    try:
        build_urdf(dict(base))
    except MissingDependency as exc:
        pytest.skip(str(exc))
    for k in scenario_keys.ROBOT_URDF.keys:
        if k.default_toml is None:
            continue
        a = build_urdf(dict(base))
        b = build_urdf(dict(base, **{k.name: toml_value(k.default_toml)}))
        sa = a.snapshot(a.q0, np.zeros(a.n_joints))
        sb = b.snapshot(b.q0, np.zeros(b.n_joints))
        assert a.task_dim == b.task_dim, k.name
        np.testing.assert_array_equal(sa.g, sb.g, err_msg=k.name)
        np.testing.assert_array_equal(sa.J, sb.J, err_msg=k.name)
