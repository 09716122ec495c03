"""The contract of :class:`torquemin.methods.Method`, checked on every registered method
(a method added to the registry is tested here without touching this file), and every
declared compiled path against its reference.

The contract (methods/base.py): ``name`` is the registry key, every ``Params`` field has
a default of a supported type, unknown and mistyped parameters are refused with a
``MethodError`` naming the parameter, ``step`` returns a ``Step`` whose ``qdd`` and
``tau`` are finite ``(n,)`` arrays with ``tau = M qdd + S qd + g``, a ``Status``, and
``tau_future`` / ``task_slack`` present exactly when the class says so.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import torquemin as tm
from torquemin import kernels
from torquemin.errors import MethodError

NAMES = list(tm.METHODS)
COMPILED = [name for name, cls in tm.METHODS.items() if cls.has_compiled_step()]
FUSED = [name for name, cls in tm.METHODS.items() if cls.has_compiled_control()]
TYPES = (float, int, bool, str)


def problem():
    return tm.load_scenario("short").problem()


def states(robot, rng, count=6):
    yield 0.0, robot.q0, np.zeros(robot.n_joints)
    for _ in range(count - 1):
        yield (float(rng.uniform(0.0, 0.7)), robot.q0 + rng.normal(scale=0.2, size=robot.n_joints),
               rng.normal(scale=0.5, size=robot.n_joints))


@pytest.mark.parametrize("name", NAMES)
def test_class_attributes_and_defaults(name):
    cls = tm.METHODS[name]
    assert cls.name == name == name.lower()
    assert isinstance(cls.description, str) and cls.description and "\n" not in cls.description
    method = cls()  # every parameter has a default
    for f in dataclasses.fields(cls.Params):
        assert f.default is not dataclasses.MISSING, f"{name}.{f.name} has no default"
        assert isinstance(getattr(method.params, f.name), TYPES), f.name
    assert method.describe_params() == dataclasses.asdict(cls.Params())
    assert repr(method).startswith(cls.__name__ + "(")
    assert tm.make_method(name.upper()).describe_params() == method.describe_params()


@pytest.mark.parametrize("name", NAMES)
def test_validation_names_the_parameter(name):
    cls = tm.METHODS[name]
    with pytest.raises(MethodError) as err:
        cls(no_such_parameter=1.0)
    assert err.value.field == "param" and "no_such_parameter" in str(err.value)
    for f in dataclasses.fields(cls.Params):
        wrong = "text" if f.type in (float, int, bool, "float", "int", "bool") else 1.5
        with pytest.raises(MethodError) as err:
            cls(**{f.name: wrong})
        assert f.name in str(err.value)
        if f.type in (float, "float"):
            for bad in (float("nan"), float("inf")):
                with pytest.raises(MethodError):
                    cls(**{f.name: bad})


@pytest.mark.parametrize("name", NAMES)
def test_step_shapes_units_and_status(name, rng):
    prob = problem()
    robot = prob.robot
    n, m = robot.n_joints, robot.task_dim
    method = tm.make_method(name)
    for t, q, qd in states(robot, rng):
        snap = robot.snapshot(q, qd)
        step = method.step(prob, snap, t)
        assert isinstance(step, tm.Step)
        assert isinstance(step.status, tm.Status)
        for value in (step.qdd, step.tau):
            assert isinstance(value, np.ndarray) and value.shape == (n,)
            assert np.all(np.isfinite(value))
        # tau [N m] is the inverse dynamics of qdd [rad/s^2] at the snapshot
        scale = 1.0 + np.abs(step.tau).max()
        assert np.allclose(step.tau, snap.M @ step.qdd + snap.n, atol=1e-9 * scale)
        assert (step.tau_future is not None) == method.has_future_torque
        if step.tau_future is not None:
            assert step.tau_future.shape == (n,) and np.all(np.isfinite(step.tau_future))
        assert (step.task_slack is not None) == method.has_task_slack
        if step.task_slack is not None:
            assert step.task_slack.shape == (m,)


@pytest.mark.parametrize("name", NAMES)
def test_reference_step_meets_the_same_contract(name, rng):
    prob = problem()
    robot = prob.robot
    method = tm.make_method(name)
    t, q, qd = next(states(robot, rng))
    with kernels.reference_path():
        snap = robot.snapshot(q, qd)
        step = method.reference_step(prob, snap, t)
    assert isinstance(step.status, tm.Status) and step.qdd.shape == (robot.n_joints,)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="no compiled kernels (numba missing or "
                    "TORQUEMIN_NO_NUMBA)")
@pytest.mark.parametrize("name", COMPILED)
def test_compiled_step_equals_reference_step(name, rng):
    """Every method that declares a compiled path: the same step as its reference, at
    random states, to 1e-9 (relative to the torque scale)."""
    prob = problem()
    robot = prob.robot
    method = tm.make_method(name)
    compiled = method.compiled_step(prob)
    assert compiled is not None, f"{name} declares a compiled step but has none on a planar line"
    for t, q, qd in states(robot, rng):
        fast = compiled(prob, robot.snapshot(q, qd), t)
        with kernels.reference_path():
            ref = tm.make_method(name).reference_step(prob, robot.snapshot(q, qd), t)
        scale = 1.0 + np.abs(ref.tau).max()
        assert fast.status == ref.status
        assert np.allclose(fast.tau, ref.tau, rtol=0, atol=1e-9 * scale)
        assert np.allclose(fast.qdd, ref.qdd, rtol=1e-9, atol=1e-9 * scale)


def test_step_dispatches_once_per_problem(monkeypatch):
    """``Method.step`` asks ``compiled_step`` once per problem, and again when the kernel
    switch changes."""
    prob = problem()
    method = tm.make_method("mtn")
    calls = []
    original = type(method).compiled_step

    def counting(self, p):
        calls.append(p)
        return original(self, p)

    monkeypatch.setattr(type(method), "compiled_step", counting)
    snap = prob.robot.snapshot(prob.robot.q0, np.zeros(3))
    for k in range(5):
        method.step(prob, snap, 0.001 * k)
    assert len(calls) == (1 if kernels.enabled() else 0)
    other = tm.load_scenario("long").problem()
    method.step(other, other.robot.snapshot(other.robot.q0, np.zeros(3)), 0.0)
    assert len(calls) == (2 if kernels.enabled() else 0)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="no compiled kernels (numba missing or "
                    "TORQUEMIN_NO_NUMBA)")
@pytest.mark.parametrize("name", FUSED)
def test_whole_control_step_equals_snapshot_then_step(name):
    """Every method with a whole-control-step kernel: the closed loop with the model
    inside the kernel is the closed loop of snapshot-then-compiled-step, bit for bit
    (the same kernels), and both report their timings."""
    prob = problem()
    fused = tm.simulate(prob, tm.make_method(name))
    assert fused.meta["model_in_step"] is True
    separate_method = tm.make_method(name)
    separate_method.compiled_control = lambda p: None  # type: ignore[method-assign]
    separate = tm.simulate(prob, separate_method)
    assert separate.meta["model_in_step"] is False
    for series in ("q", "qd", "qdd", "tau", "x", "tracking_error", "status", "tau_future"):
        a, b = getattr(fused, series), getattr(separate, series)
        assert (a is None) == (b is None), series
        if a is not None:
            assert np.array_equal(a, b), series
    values = tm.metrics(fused)
    assert values["model_time_us_median"] is None  # inside the step's own call
    assert values["control_step_us_median"] == values["step_time_us_median"] > 0
    assert tm.metrics(separate)["control_step_us_median"] >= \
        tm.metrics(separate)["step_time_us_median"]


def test_a_subclass_that_changes_the_step_loses_the_inherited_kernels():
    """Subclassing a method with kernels and overriding ``reference_step`` (or ``step``)
    runs the new step: the parent's compiled paths no longer apply."""
    from torquemin.methods.mtn import MTN

    class Halved(MTN):
        def reference_step(self, problem, snap, t):
            step = super().reference_step(problem, snap, t)
            return tm.Step(qdd=step.qdd, tau=step.tau, status=tm.Status.SOLVER_INEXACT)

    class Stepped(MTN):
        def step(self, problem, snap, t):
            return Halved().reference_step(problem, snap, t)

    assert MTN.has_compiled_step() and MTN.has_compiled_control()
    for cls in (Halved, Stepped):
        assert not cls.has_compiled_step() and not cls.has_compiled_control()
        result = tm.simulate(problem(), cls())
        assert np.all(result.status == int(tm.Status.SOLVER_INEXACT)), cls.__name__


def test_a_step_cannot_be_changed():
    step = tm.Step(np.zeros(3), np.ones(3))
    with pytest.raises(AttributeError):
        step.tau = np.zeros(3)
    assert step.status is tm.Status.OK and step.tau_future is None and step.task_slack is None
