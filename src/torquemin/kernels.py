"""The switch between the compiled per-step kernels and the plain numpy reference.

The fast path of every method (and of :meth:`PlanarArm.snapshot`) runs compiled numba
kernels (:mod:`torquemin._kernels_numba`, extra ``fast``: ``pip install
torquemin[fast]``). It is used when numba is installed, the robot is a
:class:`~torquemin.robots.PlanarArm` and the trajectory a plain straight
:class:`~torquemin.trajectories.Line`; everything else runs the numpy reference code,
which is also what the tests compare every fast path with. Without numba, or with the
environment variable ``TORQUEMIN_NO_NUMBA=1``, or inside :func:`reference_path`,
only the reference runs.

>>> from torquemin import kernels
>>> with kernels.reference_path():
...     kernels.enabled()
False
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from typing import Iterator

import numpy as np

#: Whether numba can be imported (checked without importing it).
AVAILABLE = (importlib.util.find_spec("numba") is not None
             and os.environ.get("TORQUEMIN_NO_NUMBA", "") in ("", "0"))

_state = {"enabled": AVAILABLE, "module": None,
          "reference": os.environ.get("TORQUEMIN_NO_NUMBA", "") not in ("", "0")}


def enabled() -> bool:
    """True when the compiled kernels are in use."""
    return _state["enabled"]


def fast_paths() -> bool:
    """True unless the plain reference was asked for (:func:`reference_path`,
    ``set_enabled(False)`` or ``TORQUEMIN_NO_NUMBA=1``): the numpy fast paths that need
    no numba (the exact PTR's model terms and its phase 1 on Pinocchio robots) run then,
    with or without numba installed."""
    return not _state["reference"]


def set_enabled(flag: bool) -> None:
    """Use the compiled kernels (``True``, only if numba is installed) or the numpy
    reference (``False``) from now on."""
    _state["enabled"] = bool(flag) and AVAILABLE
    _state["reference"] = not flag


@contextlib.contextmanager
def reference_path() -> Iterator[None]:
    """Run the plain numpy reference inside the ``with`` block."""
    before = _state["enabled"], _state["reference"]
    _state["enabled"], _state["reference"] = False, True
    try:
        yield
    finally:
        _state["enabled"], _state["reference"] = before


def compiled():
    """The numba kernel module (imported, and its kernels compiled or loaded from the
    on-disk cache, on first use)."""
    if _state["module"] is None:
        from torquemin import _kernels_numba

        _state["module"] = _kernels_numba
    return _state["module"]


def line_scalars(trajectory, t: float) -> tuple[float, float, float] | None:
    """For a straight :class:`~torquemin.trajectories.Line` whose ``sample`` is the
    base one: ``(s, ds/dt, d2s/dt2)`` at ``t`` [s], so that ``x_d = start + d s``,
    ``xd_d = d ds/dt``, ``xdd_d = d d2s/dt2`` (the same arithmetic as ``sample``).
    ``None`` for any other trajectory."""
    from torquemin.trajectories import Line

    if not isinstance(trajectory, Line) or type(trajectory).sample is not Line.sample:
        return None
    T = trajectory.duration
    if t < 0.0:  # the same branches as Line.sample (tests compare the two)
        return 0.0, 0.0, 0.0
    if t >= T:
        return 1.0, 0.0, 0.0
    s, ds, dds = trajectory.timing(t / T)
    return s, ds / T, dds / T**2


class FastContext:
    """The constant arrays the compiled kernels need for one problem (contiguous
    float64 copies): the planar arm's coefficients, the line reference, the gains, the
    torque limits [N m]."""

    __slots__ = ("problem", "arm", "start", "displacement", "kp", "kd", "lower", "upper",
                 "mid", "weight_sqrt", "zeros", "ones", "n_joints")

    def __init__(self, problem) -> None:
        robot = problem.robot
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64).copy()  # noqa: E731
        self.problem = problem
        self.arm = planar_coefficients(robot)
        self.start = f(problem.trajectory.start)
        self.displacement = f(problem.trajectory.displacement)
        self.kp, self.kd = f(problem.kp), f(problem.kd)
        self.lower, self.upper = f(robot.torque_lower), f(robot.torque_upper)
        self.mid = 0.5 * (self.upper + self.lower)
        self.weight_sqrt = 1.0 / (self.upper - self.lower)
        self.n_joints = robot.n_joints
        self.zeros, self.ones = np.zeros(self.n_joints), np.ones(self.n_joints)


def planar_coefficients(robot) -> tuple:
    """``(K, inertia, lengths, mu, gx, gy)`` of a :class:`PlanarArm` for the kernels."""
    f = lambda a: np.ascontiguousarray(a, dtype=np.float64).copy()  # noqa: E731
    c = robot._c
    return (f(c["K"]), f(robot.link_inertia), f(robot.link_lengths), f(c["mu"]),
            float(robot.gravity[0]), float(robot.gravity[1]))


def fast_context(cache: dict, problem) -> FastContext | None:
    """The :class:`FastContext` of ``problem`` when the fast path applies (kernels
    enabled, a planar arm, a plain line), else ``None``. ``cache`` is a dict owned by
    the caller (one per method instance) that keeps the last context."""
    if not _state["enabled"]:
        return None
    if cache.get("problem") is problem:
        return cache["ctx"]
    from torquemin.robots.planar import PlanarArm

    ctx = None
    if isinstance(problem.robot, PlanarArm) and line_scalars(problem.trajectory, 0.0) is not None:
        ctx = FastContext(problem)
    cache["problem"], cache["ctx"] = problem, ctx
    return ctx
