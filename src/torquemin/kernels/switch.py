"""The switch between the compiled per-step kernels and the plain numpy reference.

The compiled path of every method (and of :meth:`PlanarArm.snapshot`) runs numba
kernels (:mod:`torquemin.kernels._numba`, extra ``fast``: ``pip install
torquemin[fast]``). Which problems a method's compiled path covers is the method's own
business (:meth:`torquemin.methods.Method.compiled_step`); this switch only says whether
compiled code may run at all. Everything else runs the numpy reference code, which is
also what the tests compare every compiled path with. Without numba, or with the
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

#: Whether numba can be imported (checked without importing it).
AVAILABLE = (importlib.util.find_spec("numba") is not None
             and os.environ.get("TORQUEMIN_NO_NUMBA", "") in ("", "0"))

_state = {"enabled": AVAILABLE, "module": None, "urdf_module": None,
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
        from torquemin.kernels import _numba

        _state["module"] = _numba
    return _state["module"]


def compiled_urdf():
    """The numba kernels for URDF robots (:mod:`torquemin.kernels._numba_urdf`),
    imported on first use like :func:`compiled`."""
    if _state["urdf_module"] is None:
        from torquemin.kernels import _numba_urdf

        _state["urdf_module"] = _numba_urdf
    return _state["urdf_module"]


def daqp_binding(primal_tol: float):
    """DAQP's C solver for the compiled kernels (:mod:`torquemin.kernels._daqp`): its
    checked binding for ``primal_tol``, or ``None`` (numba or ``daqp`` missing, a
    ``daqp`` version whose struct layout was not checked, or a disagreement with the
    Python wrapper on its test problems)."""
    if not AVAILABLE:
        return None
    from torquemin.kernels import _daqp

    return _daqp.binding(primal_tol)


def daqp_proximal_settings(primal_tol: float, eps_prox: float, eta_prox: float):
    """DAQP's settings for the kernels' calls with proximal-point weights ``eps_prox``
    and ``eta_prox`` (an LP: :func:`torquemin.kernels._daqp.proximal_settings`), checked
    against the Python wrapper, or ``None`` (no binding, or a disagreement)."""
    if not AVAILABLE:
        return None
    from torquemin.kernels import _daqp

    return _daqp.proximal_settings(primal_tol, eps_prox, eta_prox)
