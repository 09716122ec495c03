"""Analytic n-link planar arm (revolute joints, numpy).

Joint ``i`` turns link ``i`` relative to link ``i-1``; absolute link angles are
``theta = T q`` with ``T`` the lower-triangular matrix of ones. In absolute angles the
kinetic energy has the closed form

    M_abs[j, k] = K[j, k] cos(theta_j - theta_k) + delta_jk I_j,
    K = a^T diag(m) a,   a[i, j] = l_j (j < i), c_i (j = i), 0 (j > i),

(``c_i`` the centre of mass of link ``i`` measured from its joint, ``I_i`` its inertia
about that centre). Its Christoffel factorisation is
``S_abs[j, k] = K[j, k] sin(theta_j - theta_k) thetad_k``, and since ``theta = T q`` is
linear the joint-space quantities are ``M = T^T M_abs T`` and ``S = T^T S_abs T`` (so
``Mdot - 2 S`` stays skew-symmetric). The task is the end-effector position in the
plane (m = 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from torquemin import kernels
from torquemin.errors import UserInputError
from torquemin.core.model import Snapshot, check_redundant, joint_limits


@dataclass(frozen=True)
class PlanarArm:
    """An n-link planar arm whose task is the end-effector position (m = 2).

    Parameters
    ----------
    link_lengths : (n,) link lengths [m].
    link_masses : (n,) link masses [kg].
    link_com : (n,) distance of each link's centre of mass from its joint [m];
        default: mid-link.
    link_inertia : (n,) moment of inertia of each link about its centre of mass
        [kg m^2]; default: a uniform rod, ``m l^2 / 12``.
    gravity : (2,) gravity acceleration in the plane of motion [m/s^2]; zero for a
        horizontal plane (the report's case).
    torque_limits : (n,) symmetric limits ``|tau_i| <= torque_limits[i]`` [N m].
    q0 : (n,) start configuration [rad].
    name : a label for tables and plots.
    position_limits : (n, 2) ``[[lower, upper], ...]`` joint position limits [rad];
        default none (``-inf, inf``: the report's arm has none).
    velocity_limits : (n,) symmetric ``|qd_i| <= v_i`` [rad/s]; default none (inf).

    Examples
    --------
    >>> import numpy as np
    >>> arm = report_arm()
    >>> snap = arm.snapshot(arm.q0, np.zeros(3))
    >>> np.round(snap.x, 4)
    array([ 1.4142, -0.4142])
    """

    link_lengths: np.ndarray
    link_masses: np.ndarray
    torque_limits: np.ndarray
    q0: np.ndarray
    link_com: np.ndarray = None  # type: ignore[assignment]  # None: mid-link
    link_inertia: np.ndarray = None  # type: ignore[assignment]  # None: a uniform rod
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    name: str = "planar arm"
    position_limits: np.ndarray | None = None
    velocity_limits: np.ndarray = None  # type: ignore[assignment]  # None: no limits
    if TYPE_CHECKING:  # set in __post_init__ (not a dataclass field at run time)
        _c: dict[str, Any] = field(init=False, repr=False, compare=False)
        position_lower: np.ndarray = field(init=False)
        position_upper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        def arr(value: Any, what: str) -> np.ndarray:
            a = np.array(value, dtype=float, ndmin=1)
            if a.ndim != 1:
                raise UserInputError("must be a list of numbers", field=what)
            if not np.all(np.isfinite(a)):
                raise UserInputError("must be finite numbers", field=what)
            a.setflags(write=False)
            return a

        lengths = arr(self.link_lengths, "robot.link_lengths")
        n = lengths.size
        if n < 2:
            raise UserInputError("a planar arm needs at least 2 links", field="robot.link_lengths")
        object.__setattr__(self, "link_lengths", lengths)
        for name in ("link_masses", "torque_limits", "q0"):
            a = arr(getattr(self, name), f"robot.{name}")
            if a.size != n:
                raise UserInputError(
                    f"has {a.size} entries, need one per link ({n})", field=f"robot.{name}"
                )
            object.__setattr__(self, name, a)
        com = lengths / 2 if self.link_com is None else arr(self.link_com, "robot.link_com")
        inertia = (
            self.link_masses * lengths**2 / 12
            if self.link_inertia is None
            else arr(self.link_inertia, "robot.link_inertia")
        )
        for what, a in (("robot.link_com", com), ("robot.link_inertia", inertia)):
            if a.size != n:
                raise UserInputError(f"has {a.size} entries, need one per link ({n})", field=what)
        object.__setattr__(self, "link_com", arr(com, "robot.link_com"))
        object.__setattr__(self, "link_inertia", arr(inertia, "robot.link_inertia"))
        gravity = arr(self.gravity, "robot.gravity")
        if gravity.size != 2:
            raise UserInputError("must be a 2-vector in the plane [m/s^2]", field="robot.gravity")
        object.__setattr__(self, "gravity", gravity)
        if np.any(lengths <= 0):
            raise UserInputError("link lengths must be > 0 [m]", field="robot.link_lengths")
        if np.any(self.link_masses <= 0):
            raise UserInputError("link masses must be > 0 [kg]", field="robot.link_masses")
        if np.any(self.link_inertia < 0):
            raise UserInputError("link inertias must be >= 0 [kg m^2]", field="robot.link_inertia")
        if np.any(self.link_com < 0) or np.any(self.link_com > lengths):
            raise UserInputError("centres of mass must lie on the link, 0 <= c <= l [m]",
                                 field="robot.link_com")
        if np.any(self.torque_limits <= 0):
            raise UserInputError("torque limits must be > 0 [N m]", field="robot.torque_limits")
        check_redundant(n, 2)
        lower, upper, velocity = joint_limits(n, self.position_limits, self.velocity_limits,
                                              self.q0)
        object.__setattr__(self, "position_lower", lower)  # (n,) [rad]
        object.__setattr__(self, "position_upper", upper)  # (n,) [rad]
        object.__setattr__(self, "velocity_limits", velocity)  # (n,) [rad/s]

        # Constant coefficients of the closed-form dynamics (see the module docstring).
        a = np.zeros((n, n))
        for i in range(n):
            a[i, :i] = lengths[:i]
            a[i, i] = self.link_com[i]
        K = a.T @ (self.link_masses[:, None] * a)
        T = np.tril(np.ones((n, n)))
        consts = {
            "K": K,
            "T": T,
            "mu": self.link_masses @ a,  # first mass moment per absolute angle [kg m]
        }
        for v in consts.values():
            v.setflags(write=False)
        object.__setattr__(self, "_c", consts)

    # ------------------------------------------------------------------ interface
    @property
    def n_joints(self) -> int:
        return self.link_lengths.size

    @property
    def task_dim(self) -> int:
        return 2

    @property
    def torque_upper(self) -> np.ndarray:
        return self.torque_limits

    @property
    def torque_lower(self) -> np.ndarray:
        return -self.torque_limits

    def snapshot(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """M, S, g, J, h and x at ``(q, qd)`` [SI units, radians]. Runs the compiled
        kernel when :mod:`torquemin.kernels` is enabled, else :meth:`snapshot_reference`."""
        if kernels.enabled():
            coef = self._c.get("kernel")
            if coef is None:
                coef = self._c["kernel"] = self.kernel_coefficients()
            q = np.array(q, dtype=float)  # own, writable copies: one kernel signature
            qd = np.array(qd, dtype=float)
            M, S, g, J, h, x = kernels.compiled().planar_model(q, qd, *coef)
            return Snapshot(q=q, qd=qd, M=M, S=S, g=g, J=J, h=h, x=x)
        return self.snapshot_reference(q, qd)

    @property
    def dynamics_coefficients(self) -> dict[str, np.ndarray]:
        """The constant coefficients of the closed-form dynamics (read-only arrays):
        ``K`` (n, n) [kg m^2], ``T`` (n, n) the relative-to-absolute angle map, ``mu``
        (n,) the first mass moment per absolute angle [kg m] (module docstring)."""
        return {key: self._c[key] for key in ("K", "T", "mu")}

    def kernel_coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                           float, float]:
        """``(K, inertia, lengths, mu, gx, gy)``: the arm's constants as the compiled
        kernels take them (contiguous float64 copies; ``K`` [kg m^2] the coupling
        coefficients, ``inertia`` [kg m^2], ``lengths`` [m], ``mu`` [kg m], gravity
        [m/s^2])."""
        def f(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(a, dtype=np.float64).copy()

        c = self._c
        return (f(c["K"]), f(self.link_inertia), f(self.link_lengths), f(c["mu"]),
                float(self.gravity[0]), float(self.gravity[1]))

    def snapshot_reference(self, q: np.ndarray, qd: np.ndarray) -> Snapshot:
        """The numpy reference of :meth:`snapshot`."""
        K, T, mu = self._c["K"], self._c["T"], self._c["mu"]
        theta = np.cumsum(q)
        thetad = np.cumsum(qd)
        cos, sin = np.cos(theta), np.sin(theta)
        cos_diff = np.outer(cos, cos) + np.outer(sin, sin)  # cos(theta_j - theta_k)
        sin_diff = np.outer(sin, cos) - np.outer(cos, sin)  # sin(theta_j - theta_k)
        M_abs = K * cos_diff
        M_abs[np.diag_indices_from(M_abs)] += self.link_inertia
        S_abs = K * sin_diff * thetad
        M = T.T @ M_abs @ T
        S = T.T @ S_abs @ T
        gx, gy = self.gravity
        g = T.T @ (mu * (gx * sin - gy * cos))
        lc, ls = self.link_lengths * cos, self.link_lengths * sin
        x = np.array([lc.sum(), ls.sum()])
        J = np.vstack([-ls, lc]) @ T
        h = -np.array([lc @ thetad**2, ls @ thetad**2])
        return Snapshot(q=np.asarray(q, float), qd=np.asarray(qd, float),
                        M=M, S=S, g=g, J=J, h=h, x=x)

    def inverse_dynamics_derivatives(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
                                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(tau, dtau_dq, dtau_dqd)`` of the inverse dynamics ``tau = M(q) qdd + S(q, qd)
        qd + g(q)`` [N m] at ``(q, qd, qdd)`` [rad, rad/s, rad/s^2]: the torque and its
        (n, n) derivatives [N m/rad, N m s/rad], in closed form. In absolute angles
        (``alpha = T qdd``, ``omega = T qd``) the torque is ``tau_abs_j = sum_k K_jk
        (cos(theta_j - theta_k) alpha_k + sin(theta_j - theta_k) omega_k^2) + I_j alpha_j
        + mu_j (g_x sin theta_j - g_y cos theta_j)``, so with ``Q_jk = K_jk (sin(theta_j -
        theta_k) alpha_k - cos(theta_j - theta_k) omega_k^2)`` its derivative in
        ``theta`` is ``Q`` off the diagonal and ``-sum_{k != j} Q_jk + mu_j (g_x cos
        theta_j + g_y sin theta_j)`` on it, in ``omega`` ``2 K_jk sin(theta_j - theta_k)
        omega_k``; the joint-space ones are ``T^T (.) T`` (``tau = T^T tau_abs``)."""
        K, T, mu = self._c["K"], self._c["T"], self._c["mu"]
        q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
        snap = self.snapshot_reference(q, qd)
        theta = np.cumsum(q)
        omega, alpha = np.cumsum(qd), np.cumsum(qdd)
        cos, sin = np.cos(theta), np.sin(theta)
        cos_diff = np.outer(cos, cos) + np.outer(sin, sin)
        sin_diff = np.outer(sin, cos) - np.outer(cos, sin)
        Q = K * (sin_diff * alpha - cos_diff * omega**2)
        gx, gy = self.gravity
        D_theta = Q.copy()
        D_theta[np.diag_indices_from(Q)] = (np.diag(Q) - Q.sum(axis=1)
                                            + mu * (gx * cos + gy * sin))
        D_omega = 2.0 * K * sin_diff * omega
        tau = snap.M @ qdd + snap.S @ qd + snap.g
        return tau, T.T @ D_theta @ T, T.T @ D_omega @ T

    def task_value(self, q: np.ndarray) -> np.ndarray:
        """End-effector position ``f(q)`` [m]."""
        theta = np.cumsum(q)
        return np.array([self.link_lengths @ np.cos(theta), self.link_lengths @ np.sin(theta)])

    def task_error(self, x_desired: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Position error ``x_desired - x`` [m]."""
        return np.asarray(x_desired) - np.asarray(x)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """(n + 1, 2) positions of the base, every joint and the end effector [m]."""
        theta = np.cumsum(q)
        steps = self.link_lengths[:, None] * np.column_stack([np.cos(theta), np.sin(theta)])
        return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])

    def reach(self) -> tuple[float, float]:
        """Inner and outer radius of the reachable annulus around the base [m]."""
        total = float(self.link_lengths.sum())
        inner = max(0.0, 2 * float(self.link_lengths.max()) - total)
        return inner, total

    def check_reachable(self, points: np.ndarray, margin: float = 1e-6) -> None:
        """Raise :class:`UserInputError` if any task point lies outside the workspace."""
        inner, outer = self.reach()
        radii = np.linalg.norm(np.atleast_2d(points), axis=1)
        bad = np.flatnonzero((radii > outer - margin) | (radii < inner + margin))
        if bad.size:
            p = np.atleast_2d(points)[bad[0]]
            raise UserInputError(
                f"the target passes through ({p[0]:.4f}, {p[1]:.4f}) m, at {radii[bad[0]]:.4f} m "
                f"from the base, outside the reachable annulus {inner:.4f} < r < {outer:.4f} m",
                field="trajectory.displacement",
            )


def report_arm() -> PlanarArm:
    """The report's 3R arm: uniform links of 1 m and 10 kg, limits +-54, +-24, +-6 N m,
    horizontal plane (no gravity), start ``q0 = (-45, 135, -135)`` deg."""
    return PlanarArm(
        link_lengths=np.ones(3),
        link_masses=np.full(3, 10.0),
        torque_limits=np.array([54.0, 24.0, 6.0]),
        q0=np.deg2rad([-45.0, 135.0, -135.0]),
        name="report 3R arm",
    )
