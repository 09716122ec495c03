"""torquemin: torque-optimal redundancy resolution for robot manipulators.

>>> import torquemin as tm
>>> scenario = tm.load_scenario("short")
>>> result = tm.simulate(scenario.problem(), tm.make_method("mbp"))
>>> round(tm.metrics(result)["max_tracking_error"], 6) < 2e-3
True
"""

__version__ = "0.1.0"

import os as _os

# Every matrix here is tiny (n <= 7 or so): BLAS threads only add overhead, and two
# processes with threaded BLAS on two cores run several times slower than with one
# thread each. Set these variables yourself (before importing numpy) to override.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from torquemin.methods import METHODS, make_method  # noqa: E402
from torquemin.metrics import metrics  # noqa: E402
from torquemin.problem import Problem  # noqa: E402
from torquemin.result import Result  # noqa: E402
from torquemin.scenarios import load_scenario  # noqa: E402
from torquemin.simulate import simulate  # noqa: E402

__all__ = ["METHODS", "make_method", "metrics", "Problem", "Result", "load_scenario",
           "simulate", "__version__"]
