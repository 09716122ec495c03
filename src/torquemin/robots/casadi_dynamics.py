"""Rigid-body dynamics of a Pinocchio model as CasADi expressions.

The PyPI ``pin`` wheel ships no ``pinocchio.casadi``, so a CasADi/IPOPT transcription
cannot call Pinocchio's templated algorithms on symbols. This module reads a
:class:`pinocchio.Model` once (its kinematic tree, joint placements, inertias,
armature, gravity and frames) into a plain :class:`KinematicTree` of NumPy arrays and
rebuilds the algorithms on CasADi symbols:

- :meth:`CasadiDynamics.rnea_expr`: recursive Newton-Euler inverse dynamics in the
  joint frames, ``tau = M(q) a + c(q, v) + g(q)`` (as ``pinocchio.rnea``, armature
  included);
- :meth:`CasadiDynamics.mass_matrix_expr`: the joint-space inertia by the composite
  rigid-body algorithm in world axes (as ``pinocchio.crba``, symmetric, armature on
  the diagonal);
- :meth:`CasadiDynamics.frame_placement_expr`: the world placement of a frame (as
  ``data.oMf[frame_id]`` after ``pinocchio.framesForwardKinematics``).

The ``*_expr`` methods accept any CasADi type (``SX``, ``MX``, ``DM``) and can be
inlined in a larger graph; the cached :class:`casadi.Function` attributes
(:attr:`CasadiDynamics.rnea`, ``gravity``, ``nonlinear_effects``, ``mass_matrix``,
``frame_position``, ``frame_rotation``) are built on first use. ``SX`` is the default
symbol type: on the robots tested it evaluates about 10x faster than ``MX`` and its
derivatives are cheap scalar graphs (see ``NOTES.md``).

Supported joints are those with one coordinate: revolute about x, y, z or any axis
(``JointModelRX``/``RY``/``RZ``/``RevoluteUnaligned``) and prismatic ones
(``JointModelPX``/``PY``/``PZ``/``PrismaticUnaligned``). These are exactly the joints
of torquemin's URDF models, whose continuous joints are read as revolute ones and
whose gripper fingers are locked by a reduced model. Anything else (free-flyer,
spherical, planar, unbounded revolute, mimic, composite) raises a ``ValueError``
naming the joint.

Conventions are Pinocchio's: spatial motions and forces are ``(linear, angular)``
pairs, accelerations are spatial (not classical), ``model.gravity`` is the gravity
acceleration in world axes [m/s^2] (default ``(0, 0, -9.81)``), SI units throughout.

Examples
--------
>>> import pinocchio as pin                                     # doctest: +SKIP
>>> model = pin.buildSampleModelManipulator()                   # doctest: +SKIP
>>> dyn = CasadiDynamics.from_model(model, model.nframes - 1)  # doctest: +SKIP
>>> tau = dyn.rnea(q, v, a)          # casadi.DM, or symbolic on SX/MX  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, Union

import numpy as np

from torquemin._optional import import_casadi

if TYPE_CHECKING:  # the module never needs pinocchio at run time
    import casadi as cs  # CasADi ships stubs; at run time the import goes through import_casadi
    import pinocchio
else:
    cs = import_casadi()  # this module is loaded only where CasADi is wanted (the optimum)

#: A CasADi value: symbolic (``SX``, ``MX``) or numeric (``DM``).
if TYPE_CHECKING:
    # Any to mypy: one expression graph holds one CasADi type (never SX mixed with MX),
    # which the Union cannot say (CasADi's stubs rightly define no SX + MX).
    Expr = Any
else:
    Expr = Union[cs.SX, cs.MX, cs.DM]

#: Joint short names read by :meth:`KinematicTree.from_model`, with the joint kind
#: (``"R"`` revolute, ``"P"`` prismatic) and the fixed axis (``None``: read ``.axis``).
JOINT_TYPES: dict[str, tuple[str, tuple[float, float, float] | None]] = {
    "JointModelRX": ("R", (1.0, 0.0, 0.0)),
    "JointModelRY": ("R", (0.0, 1.0, 0.0)),
    "JointModelRZ": ("R", (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": ("R", None),
    "JointModelPX": ("P", (1.0, 0.0, 0.0)),
    "JointModelPY": ("P", (0.0, 1.0, 0.0)),
    "JointModelPZ": ("P", (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": ("P", None),
}

SYMBOLIC_TYPES: dict[str, type[cs.SX] | type[cs.MX]] = {"SX": cs.SX, "MX": cs.MX}


# ---------------------------------------------------------------- the tree
@dataclass(frozen=True)
class KinematicTree:
    """The kinematic and inertial data of a tree of one-coordinate joints.

    Body ``k`` (0-based, ``k = 0 .. n-1``) is Pinocchio's joint ``k + 1``; the world is
    body ``-1``. All arrays are read-only copies of the model's data.

    Attributes
    ----------
    parents : (n,) int, the parent body of each body (-1: the world); parents come
        before their children.
    kinds : tuple of n strings, ``"R"`` (revolute) or ``"P"`` (prismatic).
    axes : (n, 3), unit joint axes in the joint's own frame [-].
    idx_v : (n,) int, each joint's index in ``q``, ``v`` and ``tau``.
    rotations : (n, 3, 3), joint placement rotations (joint frame in parent frame at
        zero configuration) [-].
    translations : (n, 3), joint placement translations [m].
    masses : (n,) body masses [kg].
    coms : (n, 3), centres of mass in the joint frame [m].
    inertias : (n, 3, 3), rotational inertias about the centre of mass, joint axes
        [kg m^2].
    armature : (n,) reflected rotor inertia added to each joint [kg m^2 or kg].
    gravity : (6,) gravity as a spatial acceleration ``(linear, angular)`` in world
        axes [m/s^2, rad/s^2].
    frame_parents : (F,) int, the body of each model frame (-1: the world).
    frame_rotations : (F, 3, 3), each frame's rotation in its body frame [-].
    frame_translations : (F, 3), each frame's origin in its body frame [m].
    frame_names : tuple of F frame names.
    joint_names : tuple of n joint names.
    """

    parents: np.ndarray
    kinds: tuple[str, ...]
    axes: np.ndarray
    idx_v: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    masses: np.ndarray
    coms: np.ndarray
    inertias: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    frame_parents: np.ndarray
    frame_rotations: np.ndarray
    frame_translations: np.ndarray
    frame_names: tuple[str, ...]
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        for value in vars(self).values():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    @property
    def n(self) -> int:
        """Number of joints, ``nq = nv``."""
        return len(self.kinds)

    @classmethod
    def from_model(cls, model: "pinocchio.Model") -> "KinematicTree":
        """Read the tree of a Pinocchio model (``pin`` >= 3), once.

        Parameters
        ----------
        model : a model whose joints all have one coordinate (see
            :data:`JOINT_TYPES`), e.g. a fixed-base arm from a URDF, possibly reduced
            with ``pinocchio.buildReducedModel``.

        Raises
        ------
        ValueError : a joint type is not supported (the message names the joint), or
            the model has a coordinate layout this module does not handle.
        """
        n = model.njoints - 1
        if n < 1:
            raise ValueError("the model has no joint besides the universe")
        kinds, axes, idx_v, names = [], [], [], []
        for i in range(1, model.njoints):
            joint = model.joints[i]
            name = str(model.names[i])
            short = joint.shortname()
            if short not in JOINT_TYPES:
                raise ValueError(
                    f"joint {name!r} (index {i}) is a {short}, which casadi_dynamics does not "
                    f"support; supported: {', '.join(JOINT_TYPES)}")
            if joint.nq != 1 or joint.nv != 1 or joint.idx_q != joint.idx_v:
                raise ValueError(f"joint {name!r} (index {i}) has nq={joint.nq}, "
                                 f"nv={joint.nv}; need one coordinate with idx_q == idx_v")
            kind, fixed_axis = JOINT_TYPES[short]
            if fixed_axis is None:
                read_axis = np.array(joint.extract().axis, dtype=float).reshape(3)
                norm = float(np.linalg.norm(read_axis))
                if not np.isfinite(norm) or norm == 0.0:
                    raise ValueError(f"joint {name!r} (index {i}) has a zero axis")
                axis = read_axis / norm
            else:
                axis = np.array(fixed_axis, dtype=float)
            kinds.append(kind)
            axes.append(np.array(axis, dtype=float))
            idx_v.append(int(joint.idx_v))
            names.append(name)
        if model.nq != n or model.nv != n or sorted(idx_v) != list(range(n)):
            raise ValueError(f"the model has nq={model.nq}, nv={model.nv} for {n} joints; "
                             "need one coordinate per joint")
        placements = [model.jointPlacements[i] for i in range(1, model.njoints)]
        inertias = [model.inertias[i] for i in range(1, model.njoints)]
        armature = np.array(getattr(model, "armature", np.zeros(n)), dtype=float).reshape(-1)
        if armature.size != n:
            armature = np.zeros(n)
        gravity = model.gravity
        frames = list(model.frames)
        return cls(
            parents=np.array([int(model.parents[i]) - 1 for i in range(1, model.njoints)]),
            kinds=tuple(kinds),
            axes=np.array(axes),
            idx_v=np.array(idx_v),
            rotations=np.array([np.array(p.rotation, dtype=float) for p in placements]),
            translations=np.array([np.array(p.translation, dtype=float) for p in placements]),
            masses=np.array([float(y.mass) for y in inertias]),
            coms=np.array([np.array(y.lever, dtype=float) for y in inertias]),
            inertias=np.array([np.array(y.inertia, dtype=float) for y in inertias]),
            armature=armature,
            gravity=np.concatenate([np.array(gravity.linear, dtype=float),
                                    np.array(gravity.angular, dtype=float)]),
            frame_parents=np.array([int(f.parentJoint) - 1 for f in frames]),
            frame_rotations=np.array([np.array(f.placement.rotation, dtype=float)
                                      for f in frames]),
            frame_translations=np.array([np.array(f.placement.translation, dtype=float)
                                         for f in frames]),
            frame_names=tuple(str(f.name) for f in frames),
            joint_names=tuple(names),
        )


# ---------------------------------------------------------------- small algebra
def _const(array: np.ndarray) -> cs.DM:
    """A constant with its exact zeros dropped from the sparsity (so that ``SX`` and
    ``MX`` products skip them)."""
    return cs.sparsify(cs.DM(np.asarray(array, dtype=float)))


def _cross(a: Expr, b: Expr) -> Expr:
    """Cross product of two 3-vectors (column vectors)."""
    return cs.vertcat(a[1] * b[2] - a[2] * b[1],
                      a[2] * b[0] - a[0] * b[2],
                      a[0] * b[1] - a[1] * b[0])


def _skew(a: Expr) -> Expr:
    """The matrix ``[a]`` with ``[a] b = a x b``."""
    return cs.vertcat(cs.horzcat(0, -a[2], a[1]),
                      cs.horzcat(a[2], 0, -a[0]),
                      cs.horzcat(-a[1], a[0], 0))


def _joint_rotation(axis: np.ndarray, angle: Expr) -> Expr:
    """Rotation by ``angle`` [rad] about the unit ``axis`` (Rodrigues' formula, written
    out for the coordinate axes)."""
    c, s = cs.cos(angle), cs.sin(angle)
    if np.count_nonzero(axis) == 1:
        k = int(np.flatnonzero(axis)[0])
        sign = float(np.sign(axis[k]))
        i, j = (k + 1) % 3, (k + 2) % 3
        rows: list[list[Any]] = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
        rows[k][k] = 1
        rows[i][i], rows[j][j] = c, c
        rows[j][i], rows[i][j] = sign * s, -sign * s
        return cs.vertcat(*[cs.horzcat(*row) for row in rows])
    K = _const(np.array([[0.0, -axis[2], axis[1]],
                         [axis[2], 0.0, -axis[0]],
                         [-axis[1], axis[0], 0.0]]))
    return cs.DM.eye(3) + s * K + (1 - c) * _const(np.outer(axis, axis) - np.eye(3))


# ---------------------------------------------------------------- the dynamics
class CasadiDynamics:
    """CasADi expressions and functions of a :class:`KinematicTree`'s dynamics.

    Parameters
    ----------
    tree : the robot's tree (:meth:`KinematicTree.from_model`).
    frame_id : the Pinocchio frame index of the task frame (end effector) for
        :attr:`frame_position` and :attr:`frame_rotation`; ``None``: no default frame
        (the frame methods then need an explicit ``frame_id``).
    symbolic : ``"SX"`` (default, faster) or ``"MX"``: the symbol type of the cached
        :class:`casadi.Function` attributes.
    zero_tol : rotation entries of the joint and frame placements with a magnitude
        below this are taken as exact zeros, so that the graphs skip them (URDF
        ``rpy`` angles of +-pi/2 leave entries of ~1e-16; on the Panda this removes
        17 % of the RNEA operations). The results change by about ``zero_tol``
        relative; 0 keeps every entry.

    Attributes
    ----------
    tree : the :class:`KinematicTree`.
    n : the number of joints (``nq = nv``).
    frame_id : the default frame (``None`` if none).

    Examples
    --------
    >>> dyn = CasadiDynamics.from_model(model, frame_id)          # doctest: +SKIP
    >>> q = casadi.SX.sym("q", dyn.n)                              # doctest: +SKIP
    >>> tau = dyn.rnea_expr(q, v, a)      # inline in an OCP graph  # doctest: +SKIP
    >>> tau = dyn.rnea(q0, v0, a0)        # casadi.Function         # doctest: +SKIP
    """

    def __init__(self, tree: KinematicTree, frame_id: int | None = None, *,
                 symbolic: str = "SX", zero_tol: float = 1e-14):
        if symbolic not in SYMBOLIC_TYPES:
            raise ValueError(f"symbolic must be one of {', '.join(SYMBOLIC_TYPES)}, "
                             f"got {symbolic!r}")
        self.tree = tree
        self.n = tree.n
        self.symbolic = symbolic
        self.frame_id = None if frame_id is None else self._check_frame(frame_id)
        if not zero_tol >= 0.0:
            raise ValueError(f"zero_tol must be >= 0, got {zero_tol!r}")
        self.zero_tol = float(zero_tol)
        tr = tree
        self._R = [_const(self._prune(r)) for r in tr.rotations]
        self._p = [_const(p) for p in tr.translations]
        # motion subspace (linear, angular) of each joint in its own frame
        self._S = [(_const(a), _const(np.zeros(3))) if k == "P" else
                   (_const(np.zeros(3)), _const(a)) for k, a in zip(tr.kinds, tr.axes)]
        # inertia about the joint origin: mass, first moment h = m c [kg m],
        # rotational inertia about the origin I_o = I_c - m [c]^2 [kg m^2]
        self._h = [_const(m * c) for m, c in zip(tr.masses, tr.coms)]
        self._Io = [_const(I + m * (float(c @ c) * np.eye(3) - np.outer(c, c)))
                    for m, c, I in zip(tr.masses, tr.coms, tr.inertias)]
        for i, parent in enumerate(tr.parents):
            if not -1 <= parent < i:
                raise ValueError(f"body {i} has parent {parent}; parents must come first")

    def _prune(self, rotation: np.ndarray) -> np.ndarray:
        return np.where(np.abs(rotation) < self.zero_tol, 0.0, rotation)

    @classmethod
    def from_model(cls, model: "pinocchio.Model", frame_id: int | None = None,
                   **options: Any) -> "CasadiDynamics":
        """Read ``model`` once and return its dynamics.

        Parameters
        ----------
        model : a :class:`pinocchio.Model` of one-coordinate joints (see
            :data:`JOINT_TYPES`).
        frame_id : the task frame's index in ``model.frames`` (e.g.
            ``model.getFrameId("tool0")``), or ``None``.
        **options : ``symbolic``, ``zero_tol`` as for the class.
        """
        return cls(KinematicTree.from_model(model), frame_id, **options)

    def __repr__(self) -> str:
        frame = "" if self.frame_id is None else \
            f", frame={self.tree.frame_names[self.frame_id]!r}"
        return f"CasadiDynamics({self.n} joints{frame}, {self.symbolic})"

    def _check_frame(self, frame_id: int) -> int:
        count = len(self.tree.frame_names)
        if not isinstance(frame_id, (int, np.integer)) or not 0 <= frame_id < count:
            raise ValueError(f"frame_id must be an integer in [0, {count}), got {frame_id!r}")
        return int(frame_id)

    def _column(self, x: Expr, name: str) -> Expr:
        if x.shape == (1, self.n) and self.n > 1:
            x = x.T
        if x.shape != (self.n, 1):
            raise ValueError(f"{name} has shape {x.shape}, need ({self.n}, 1)")
        return x

    def _joint_placement(self, i: int, qi: Expr) -> tuple[Expr, Expr]:
        """The placement of body ``i`` in its parent, ``(R, p)`` [-, m]."""
        R0, p0 = self._R[i], self._p[i]
        axis = self.tree.axes[i]
        if self.tree.kinds[i] == "R":
            return cs.mtimes(R0, _joint_rotation(axis, qi)), p0
        return R0, p0 + cs.mtimes(R0, _const(axis)) * qi

    # ------------------------------------------------------------ expressions
    def rnea_expr(self, q: Expr, v: Expr | None = None, a: Expr | None = None,
                  *, gravity: bool = True) -> Expr:
        """Inverse dynamics by recursive Newton-Euler, ``tau = M(q) a + c(q, v) + g(q)``.

        Parameters
        ----------
        q : (n,) joint positions [rad or m].
        v : (n,) joint velocities [rad/s or m/s]; ``None``: zero.
        a : (n,) joint accelerations [rad/s^2 or m/s^2]; ``None``: zero.
        gravity : include the gravity torque (the model's gravity).

        Returns
        -------
        (n, 1) joint torques and forces [N m or N], of the type of the inputs;
        ``pinocchio.rnea(model, data, q, v, a)`` (including ``model.armature * a``).
        """
        n, tr = self.n, self.tree
        q = self._column(q, "q")
        v = None if v is None else self._column(v, "v")
        a = None if a is None else self._column(a, "a")
        g = tr.gravity if gravity else np.zeros(6)
        base_acc = (_const(-g[:3]), _const(-g[3:]))
        X: list[tuple[Expr, Expr]] = []
        vel: list[tuple[Expr, Expr] | None] = []
        acc: list[tuple[Expr, Expr]] = []
        force: list[list[Expr]] = []
        for i in range(n):
            k = int(tr.idx_v[i])
            R, p = self._joint_placement(i, q[k])
            X.append((R, p))
            S_lin, S_ang = self._S[i]
            parent = int(tr.parents[i])
            # velocity: v_i = X_i^-1 v_parent + S qd
            v_par = None if parent < 0 else vel[parent]
            if v_par is not None:
                lin = cs.mtimes(R.T, v_par[0] - _cross(p, v_par[1]))
                ang = cs.mtimes(R.T, v_par[1])
            else:
                lin = ang = None
            if v is not None:
                lin = S_lin * v[k] if lin is None else lin + S_lin * v[k]
                ang = S_ang * v[k] if ang is None else ang + S_ang * v[k]
            vi = None if lin is None else (lin, ang)
            vel.append(vi)
            # acceleration: a_i = X_i^-1 a_parent + S qdd + v_i x (S qd)
            a_par = base_acc if parent < 0 else acc[parent]
            al = cs.mtimes(R.T, a_par[0] - _cross(p, a_par[1]))
            aa = cs.mtimes(R.T, a_par[1])
            if a is not None:
                al, aa = al + S_lin * a[k], aa + S_ang * a[k]
            if vi is not None and v is not None:
                sl, sa = S_lin * v[k], S_ang * v[k]
                al = al + _cross(vi[1], sl) + _cross(vi[0], sa)
                aa = aa + _cross(vi[1], sa)
            acc.append((al, aa))
            # body force: f_i = I a_i + v_i x* (I v_i)
            f, nm = self._inertia_times(i, al, aa)
            if vi is not None:
                hl, ha = self._inertia_times(i, vi[0], vi[1])
                f = f + _cross(vi[1], hl)
                nm = nm + _cross(vi[1], ha) + _cross(vi[0], hl)
            force.append([f, nm])
        tau: list[Expr] = [0] * n
        for i in reversed(range(n)):
            k = int(tr.idx_v[i])
            f, nm = force[i]
            S_lin, S_ang = self._S[i]
            t = cs.dot(S_lin, f) + cs.dot(S_ang, nm)
            if a is not None and tr.armature[i] != 0.0:
                t = t + float(tr.armature[i]) * a[k]
            tau[k] = t
            parent = int(tr.parents[i])
            if parent >= 0:
                R, p = X[i]
                Rf = cs.mtimes(R, f)
                force[parent][0] = force[parent][0] + Rf
                force[parent][1] = force[parent][1] + _cross(p, Rf) + cs.mtimes(R, nm)
        return cs.vertcat(*tau)

    def _inertia_times(self, i: int, lin: Expr, ang: Expr) -> tuple[Expr, Expr]:
        """Body ``i``'s spatial inertia times a motion, in its frame:
        ``(m v - h x w, I_o w + h x v)``."""
        m, h, Io = float(self.tree.masses[i]), self._h[i], self._Io[i]
        return m * lin - _cross(h, ang), cs.mtimes(Io, ang) + _cross(h, lin)

    def body_placements_expr(self, q: Expr) -> list[tuple[Expr, Expr]]:
        """World placements ``(R, p)`` of every body (Pinocchio's ``data.oMi[1:]``)
        [-, m]."""
        q = self._column(q, "q")
        out: list[tuple[Expr, Expr]] = []
        for i in range(self.n):
            R, p = self._joint_placement(i, q[int(self.tree.idx_v[i])])
            parent = int(self.tree.parents[i])
            if parent >= 0:
                R0, p0 = out[parent]
                R, p = cs.mtimes(R0, R), p0 + cs.mtimes(R0, p)
            out.append((R, p))
        return out

    def frame_placement_expr(self, q: Expr, frame_id: int | None = None,
                             ) -> tuple[Expr, Expr]:
        """World placement of a frame, ``(R (3, 3), p (3, 1))`` [-, m]: the frame's
        axes and origin in world coordinates, Pinocchio's ``data.oMf[frame_id]``.

        Parameters
        ----------
        q : (n,) joint positions [rad or m].
        frame_id : index in ``model.frames``; default: the instance's frame.
        """
        if frame_id is None:
            if self.frame_id is None:
                raise ValueError("no frame_id: give one here or to CasadiDynamics")
            frame_id = self.frame_id
        frame_id = self._check_frame(frame_id)
        tr = self.tree
        Rf = _const(self._prune(tr.frame_rotations[frame_id]))
        pf = _const(tr.frame_translations[frame_id])
        body = int(tr.frame_parents[frame_id])
        if body < 0:
            zero = q[0] * 0
            return Rf + zero, pf + zero
        chain = []
        while body >= 0:
            chain.append(body)
            body = int(tr.parents[body])
        q = self._column(q, "q")
        R, p = self._joint_placement(chain[-1], q[int(tr.idx_v[chain[-1]])])
        for i in reversed(chain[:-1]):
            Ri, pi = self._joint_placement(i, q[int(tr.idx_v[i])])
            R, p = cs.mtimes(R, Ri), p + cs.mtimes(R, pi)
        return cs.mtimes(R, Rf), p + cs.mtimes(R, pf)

    def mass_matrix_expr(self, q: Expr) -> Expr:
        """Joint-space inertia ``M(q)`` (n, n) by the composite rigid-body algorithm in
        world axes, symmetric, with the armature on the diagonal [kg m^2, kg m, kg];
        Pinocchio's ``crba`` (symmetrised).

        Parameters
        ----------
        q : (n,) joint positions [rad or m].
        """
        n, tr = self.n, self.tree
        placements = self.body_placements_expr(q)
        axes: list[tuple[Expr, Expr]] = []
        comp: list[list[Expr]] = []
        for i, (R, p) in enumerate(placements):
            S_lin, S_ang = self._S[i]
            w = cs.mtimes(R, S_ang)
            axes.append((cs.mtimes(R, S_lin) + _cross(p, w), w))
            # the body's inertia about the world origin, in world axes
            m = float(tr.masses[i])
            Rh = cs.mtimes(R, self._h[i])
            P, H = _skew(p), _skew(Rh)
            # CasADi's stubs resolve mtimes of these Any (Expr) operands to their first
            # overload, the Sparsity one, which has no arithmetic: hence the ignore
            Io = cs.mtimes(cs.mtimes(R, self._Io[i]), R.T) - (
                cs.mtimes(H, P) + cs.mtimes(P, H) + m * cs.mtimes(P, P))  # type: ignore[operator]
            comp.append([m, Rh + m * p, Io])
        for i in reversed(range(n)):
            parent = int(tr.parents[i])
            if parent >= 0:
                comp[parent] = [x + y for x, y in zip(comp[parent], comp[i])]
        entries: dict[tuple[int, int], Expr] = {}
        for i in range(n):
            m, h, Io = comp[i]
            s_lin, s_ang = axes[i]
            f = m * s_lin - _cross(h, s_ang)
            nm = cs.mtimes(Io, s_ang) + _cross(h, s_lin)
            j = i
            while j >= 0:
                value = cs.dot(axes[j][0], f) + cs.dot(axes[j][1], nm)
                if j == i and tr.armature[i] != 0.0:
                    value = value + float(tr.armature[i])
                ki, kj = int(tr.idx_v[i]), int(tr.idx_v[j])
                entries[ki, kj] = entries[kj, ki] = value
                j = int(tr.parents[j])
        zero = q[0] * 0
        return cs.vertcat(*[cs.horzcat(*[entries.get((r, c), zero) for c in range(n)])
                            for r in range(n)])

    # ------------------------------------------------------------ functions
    def _symbols(self, *names: str) -> list[Expr]:
        kind = SYMBOLIC_TYPES[self.symbolic]
        return [kind.sym(name, self.n) for name in names]

    def _function(self, name: str, inputs: list[Expr], input_names: list[str],
                  outputs: list[Expr], output_names: list[str]) -> cs.Function:
        return cs.Function(name, inputs, outputs, input_names, output_names)

    @cached_property
    def rnea(self) -> cs.Function:
        """``rnea(q, v, a) -> tau``: inverse dynamics [N m] (:meth:`rnea_expr`)."""
        q, v, a = self._symbols("q", "v", "a")
        return self._function("rnea", [q, v, a], ["q", "v", "a"],
                              [self.rnea_expr(q, v, a)], ["tau"])

    @cached_property
    def gravity(self) -> cs.Function:
        """``gravity(q) -> g``: the generalized gravity [N m], Pinocchio's
        ``computeGeneralizedGravity``."""
        (q,) = self._symbols("q")
        return self._function("gravity", [q], ["q"], [self.rnea_expr(q)], ["g"])

    @cached_property
    def nonlinear_effects(self) -> cs.Function:
        """``nonlinear_effects(q, v) -> h``: ``c(q, v) + g(q)`` [N m], Pinocchio's
        ``nonLinearEffects``."""
        q, v = self._symbols("q", "v")
        return self._function("nonlinear_effects", [q, v], ["q", "v"],
                              [self.rnea_expr(q, v)], ["h"])

    @cached_property
    def mass_matrix(self) -> cs.Function:
        """``mass_matrix(q) -> M``: the (n, n) joint-space inertia
        (:meth:`mass_matrix_expr`)."""
        (q,) = self._symbols("q")
        return self._function("mass_matrix", [q], ["q"], [self.mass_matrix_expr(q)], ["M"])

    @cached_property
    def frame_position(self) -> cs.Function:
        """``frame_position(q) -> p``: the default frame's origin in the world (3, 1)
        [m]."""
        (q,) = self._symbols("q")
        return self._function("frame_position", [q], ["q"],
                              [self.frame_placement_expr(q)[1]], ["p"])

    @cached_property
    def frame_rotation(self) -> cs.Function:
        """``frame_rotation(q) -> R``: the default frame's axes in world coordinates
        (3, 3) [-]."""
        (q,) = self._symbols("q")
        return self._function("frame_rotation", [q], ["q"],
                              [self.frame_placement_expr(q)[0]], ["R"])


def casadi_dynamics(model: "pinocchio.Model", frame_id: int | None = None,
                    **options: Any) -> CasadiDynamics:
    """The CasADi dynamics of a Pinocchio model: :meth:`CasadiDynamics.from_model`."""
    return CasadiDynamics.from_model(model, frame_id, **options)


__all__ = ["CasadiDynamics", "KinematicTree", "casadi_dynamics", "JOINT_TYPES"]
