"""Tolerances and status codes shared by the compiled kernels and the numpy reference
code, defined once (both import them from here).

The status codes are the values of :class:`torquemin.core.step.Status` (a test checks
that they agree; the kernels cannot import the enum, which lives a layer above).
"""

#: Below this reciprocal condition number of ``G G^T`` (Cholesky diagonal ratio) the
#: task is treated as singular (:mod:`torquemin.methods.linalg`).
SINGULAR_RCOND = 1e-12
#: Damping of the singular case, relative to the largest eigenvalue of ``G G^T``.
SINGULAR_DAMPING = 1e-8
#: PTR: a torque within this fraction of its range from a limit counts as on it.
ACTIVE_TOL = 1e-9

#: DAQP's ``eq_reduction`` setting that turns its equality reduction off
#: (``DAQP_EQ_REDUCTION_OFF``): the least-distance problems of ``qp.solve_qp(...,
#: factored=True)`` are given with it (it cost them more set-up than it saved).
EQ_REDUCTION_OFF = -1

STATUS_OK = 0
STATUS_BOUND_ACTIVE = 1
STATUS_INFEASIBLE_RELAXED = 2
STATUS_SINGULAR_DAMPED = 3
STATUS_SOLVER_INEXACT = 4
