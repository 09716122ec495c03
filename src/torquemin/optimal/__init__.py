"""The whole-motion optimum: the yardstick for the local methods (CasADi and IPOPT,
extra ``torquemin[optimal]``).

- :mod:`torquemin.optimal.transcription`: the NLP on one time grid (options, grid,
  the direct transcription);
- :mod:`torquemin.optimal.solver`: continuation, the margin's bisection, and
  :func:`solve_optimal`.

Not loaded by ``import torquemin``; CasADi itself is imported on first use.
"""

from torquemin.optimal.solver import Margin, OptimalSolver, Stage, solve_optimal
from torquemin.optimal.transcription import (ACTIVE_TOL, DEFAULT_TUBE, OBJECTIVES, SUCCESS,
                                             Grid, OptimalOptions, Solution, SolverSettings,
                                             Transcription, check_robot,
                                             limit_normalisation, resample, simulation_grid,
                                             states_of)

__all__ = ["ACTIVE_TOL", "DEFAULT_TUBE", "OBJECTIVES", "SUCCESS", "Grid", "Margin",
           "OptimalOptions", "OptimalSolver", "Solution", "SolverSettings", "Stage",
           "Transcription", "check_robot", "limit_normalisation", "resample",
           "simulation_grid", "solve_optimal", "states_of"]
