"""torquemin: torque-optimal redundancy resolution for robot manipulators.

>>> import torquemin as tm
>>> scenario = tm.load_scenario("short")
>>> result = tm.simulate(scenario.problem(), tm.make_method("mbp"))
>>> round(tm.metrics(result)["max_tracking_error"], 6) < 2e-3
True
"""

import os as _os

from torquemin import _threads  # noqa: E402  (reads the user's thread settings first)

# Every matrix here is tiny (n <= 7 or so): BLAS threads only add overhead. Where numpy
# is not imported yet this sets its threads for the whole process; every run is limited
# to torquemin._threads.RUN_LIMITS whatever the import order (set the variables
# yourself to choose another number).
for _var in _threads.THREAD_VARIABLES:
    _os.environ.setdefault(_var, "1")

from torquemin import methods, plants, robots  # noqa: E402
from torquemin._version import __version__  # noqa: E402
from torquemin.core.metrics import metrics  # noqa: E402
from torquemin.core.model import Robot, Snapshot  # noqa: E402
from torquemin.core.problem import Problem  # noqa: E402
from torquemin.core.result import Result  # noqa: E402
from torquemin.core.stability import goal  # noqa: E402
from torquemin.core.step import Status, Step  # noqa: E402
from torquemin.core.trajectories import (BangBangLine, ConstantOrientationLine,  # noqa: E402
                                         Line, QuinticLine)
from torquemin.errors import (MethodError, MissingDependency, NumericalBreakdown,  # noqa: E402
                              ResultFormatError, ScenarioError, TorqueminError,
                              UserInputError)
from torquemin.methods import METHODS, Method, make_method  # noqa: E402
from torquemin.plants import Plant, make_plant  # noqa: E402
from torquemin.scenarios import list_scenarios, load_scenario  # noqa: E402
from torquemin.scenarios.run import run_scenario  # noqa: E402
from torquemin.simulate import simulate  # noqa: E402

__all__ = [
    "__version__",
    # running
    "simulate", "run_scenario", "load_scenario", "list_scenarios",
    # the vocabulary
    "Problem", "Result", "Step", "Status", "Snapshot", "Robot",
    "Line", "BangBangLine", "QuinticLine", "ConstantOrientationLine",
    # methods and plants
    "Method", "METHODS", "make_method", "Plant", "make_plant",
    # judging a run
    "metrics", "goal",
    # errors
    "TorqueminError", "UserInputError", "ScenarioError", "MethodError",
    "ResultFormatError", "MissingDependency", "NumericalBreakdown",
    # subpackages
    "methods", "plants", "robots",
]
