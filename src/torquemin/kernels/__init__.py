"""The one compiled layer: numba kernels of the per-step work, the switch that says
whether they may run, and the tolerances they share with the numpy reference code.

Nothing here imports the rest of torquemin (the layer sits right above
:mod:`torquemin.errors`); the methods and the planar arm call down into it.

- :mod:`torquemin.kernels.switch`: ``enabled``, ``fast_paths``, ``set_enabled``,
  ``reference_path``, ``compiled``, ``compiled_urdf``, ``daqp_binding``,
  ``daqp_proximal_settings`` (re-exported here);
- :mod:`torquemin.kernels.constants`: tolerances and status codes, defined once;
- :mod:`torquemin.kernels.scalar`: pure-Python routines that numba also compiles;
- :mod:`torquemin.kernels._numba`: the kernels (imported by ``compiled()`` only);
- :mod:`torquemin.kernels._daqp`: DAQP's C solver called from the kernels (loaded by
  ``daqp_binding()`` only).
"""

from torquemin.kernels.switch import (AVAILABLE, compiled, compiled_urdf, daqp_binding,
                                      daqp_proximal_settings, enabled, fast_paths,
                                      reference_path, set_enabled)

__all__ = ["AVAILABLE", "compiled", "compiled_urdf", "daqp_binding", "daqp_proximal_settings",
           "enabled", "fast_paths", "reference_path", "set_enabled"]
