"""Property: random mutations of the shipped scenario and study files, fed to the
loaders, give either a loaded object or a :class:`UserInputError` that names its
``field``; never another exception (no KeyError, TypeError, UnicodeDecodeError, ...)."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import torquemin  # noqa: E402
from torquemin.errors import UserInputError  # noqa: E402
from torquemin.scenarios import Scenario, scenario_from_dict  # noqa: E402
from torquemin.scenarios.schema import read_scenario_file, read_toml  # noqa: E402
from torquemin.sweeps.study import Study, load_study, study_from_dict  # noqa: E402

PACKAGE = Path(torquemin.__file__).parent
ROOT = PACKAGE.parents[1]
#: The planar scenarios (the URDF ones load Pinocchio models: slow, and covered by
#: their own tests); the shipped studies.
SCENARIOS = {name: read_toml(PACKAGE / "scenarios" / f"{name}.toml")
             for name in ("short", "long", "planar4r")}
STUDY_FILES = [ROOT / "studies" / "smoke.toml", ROOT / "studies" / "random_reach.toml"]
STUDIES = {p.stem: read_toml(p) for p in STUDY_FILES if p.is_file()}

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])

#: Values a hostile or careless user may write where another value belongs.
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-10**12, max_value=10**12),
    st.sampled_from([0, -1, 10**10, 10**18]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-300, 1e300, -0.0, 1e-12, 1e7, math.nan, math.inf]),
    st.text(max_size=12), st.sampled_from(["../../evil", "/abs", "a\0b", ".x", "é" * 101,
                                           "mtn", "urdf", "planar", "quintic_line"]))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=8)


def paths(data, prefix=()):
    """Every path (tuple of keys / indices) into nested dicts and lists."""
    yield prefix
    if isinstance(data, dict):
        for key, value in data.items():
            yield from paths(value, prefix + (key,))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from paths(value, prefix + (i,))


@st.composite
def mutated(draw, documents: dict):
    """A shipped document with one to three mutations: a value replaced, a key
    removed, or a key added."""
    data = copy.deepcopy(documents[draw(st.sampled_from(sorted(documents)))])
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(list(paths(data))))
        if not where:
            continue
        parent = data
        for key in where[:-1]:
            parent = parent[key]
        action = draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "replace" or (action == "remove" and isinstance(parent, list)):
            parent[where[-1]] = draw(values)
        elif action == "remove":
            del parent[where[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(values)
        else:
            parent.append(draw(values))
    return data


def check(load):
    try:
        return load()
    except UserInputError as exc:
        assert exc.field, f"{type(exc).__name__} without a field: {exc}"
        assert "\n" not in str(exc)
        return exc


@SETTINGS
@given(mutated(SCENARIOS))
def test_mutated_scenarios_load_or_name_a_field(data):
    out = check(lambda: scenario_from_dict(data, name="fuzz"))
    assert isinstance(out, (Scenario, UserInputError))


@pytest.mark.skipif(not STUDIES, reason="the shipped studies are not beside the package")
@SETTINGS
@given(mutated(STUDIES))
def test_mutated_studies_load_or_name_a_field(data):
    out = check(lambda: study_from_dict(data, name="fuzz"))
    assert isinstance(out, (Study, UserInputError))


@SETTINGS
@given(st.sampled_from(sorted(SCENARIOS)), st.data())
def test_mutated_scenario_bytes_load_or_name_a_field(tmp_path_factory, name, data):
    raw = bytearray((PACKAGE / "scenarios" / f"{name}.toml").read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    path = tmp_path_factory.mktemp("fuzz") / f"{name}.toml"
    path.write_bytes(bytes(raw))
    out = check(lambda: read_scenario_file(path))
    assert isinstance(out, (Scenario, UserInputError))
    if STUDY_FILES[0].is_file():
        study = path.with_name("study.toml")
        raw = bytearray(STUDY_FILES[0].read_bytes())
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
        study.write_bytes(bytes(raw))
        out = check(lambda: load_study(study))
        assert isinstance(out, (Study, UserInputError))
