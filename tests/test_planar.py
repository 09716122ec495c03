"""Dynamics identities of the analytic planar arm on random states."""

import numpy as np
import pytest

from torquemin.robots import PlanarArm, report_arm


def random_arm(rng, n):
    return PlanarArm(link_lengths=rng.uniform(0.3, 1.2, n), link_masses=rng.uniform(1, 10, n),
                     link_com=rng.uniform(0.1, 0.3, n), link_inertia=rng.uniform(0.01, 0.5, n),
                     gravity=np.array([0.0, -9.81]), torque_limits=np.full(n, 50.0),
                     q0=rng.uniform(-1, 1, n))


ARMS = [("report", lambda rng: report_arm()), ("random3", lambda rng: random_arm(rng, 3)),
        ("random5", lambda rng: random_arm(rng, 5))]


@pytest.mark.parametrize("name,make", ARMS)
def test_identities(name, make, rng):
    arm = make(rng)
    n = arm.n_joints
    eps = 1e-6
    for _ in range(5):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n)
        s = arm.snapshot(q, qd)
        assert np.allclose(s.M, s.M.T, atol=1e-12)
        assert np.linalg.eigvalsh(s.M).min() > 0
        # Mdot by central differences along qd
        Mdot = (arm.snapshot(q + eps * qd, qd).M - arm.snapshot(q - eps * qd, qd).M) / (2 * eps)
        skew = Mdot - 2 * s.S
        assert np.allclose(skew, -skew.T, atol=1e-7)
        # J against differences of f; h = Jdot qd against differences of J qd
        Jfd = np.column_stack([(arm.task_value(q + eps * e) - arm.task_value(q - eps * e))
                               / (2 * eps) for e in np.eye(n)])
        assert np.allclose(s.J, Jfd, atol=1e-8)
        Jdot_qd = (arm.snapshot(q + eps * qd, qd).J - arm.snapshot(q - eps * qd, qd).J) @ qd / (2 * eps)
        assert np.allclose(s.h, Jdot_qd, atol=1e-7)
        assert np.allclose(s.x, arm.task_value(q), atol=1e-14)


def test_energy_balance_of_coriolis_and_gravity(rng):
    """Lagrange's equations by differences of the Lagrangian L = qd^T M qd / 2 - U:
    d/dt(dL/dqd) - dL/dq = M qdd + S qd + g for any qdd."""
    arm = random_arm(rng, 4)
    n = 4
    q, qd, qdd = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    s = arm.snapshot(q, qd)
    eps = 1e-6

    def potential(qq):  # U from the gravity torque by integration along a ray is awkward,
        theta = np.cumsum(qq)  # so compute it directly from the link centres
        U, base = 0.0, np.zeros(2)
        for i in range(n):
            e = np.array([np.cos(theta[i]), np.sin(theta[i])])
            U -= arm.link_masses[i] * arm.gravity @ (base + arm.link_com[i] * e)
            base = base + arm.link_lengths[i] * e
        return U

    def lagrangian(qq, vv):
        return 0.5 * vv @ arm.snapshot(qq, vv).M @ vv - potential(qq)

    def momentum(qq, vv):
        return arm.snapshot(qq, vv).M @ vv

    dp = (momentum(q + eps * qd, qd + eps * qdd) - momentum(q - eps * qd, qd - eps * qdd)) / (2 * eps)
    dLdq = np.array([(lagrangian(q + eps * e, qd) - lagrangian(q - eps * e, qd)) / (2 * eps)
                     for e in np.eye(n)])
    assert np.allclose(dp - dLdq, s.M @ qdd + s.S @ qd + s.g, atol=1e-6)


def test_against_pinocchio(rng):
    pin = pytest.importorskip("pinocchio")
    arm = random_arm(rng, 3)
    model = pin.Model()
    model.gravity.linear = np.array([arm.gravity[0], arm.gravity[1], 0.0])
    parent, placement = 0, pin.SE3.Identity()
    for i in range(3):
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i}")
        com = np.array([arm.link_com[i], 0.0, 0.0])
        inertia = pin.Inertia(arm.link_masses[i], com, np.diag([0.0, arm.link_inertia[i],
                                                                arm.link_inertia[i]]))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        parent = jid
        placement = pin.SE3(np.eye(3), np.array([arm.link_lengths[i], 0.0, 0.0]))
    frame = model.addFrame(pin.Frame("ee", parent, 0, placement, pin.FrameType.OP_FRAME))
    data = model.createData()
    for _ in range(5):
        q, qd, qdd = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        s = arm.snapshot(q, qd)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.allclose(s.M, M, atol=1e-9)
        assert np.allclose(s.S, pin.computeCoriolisMatrix(model, data, q, qd), atol=1e-9)
        assert np.allclose(s.g, pin.computeGeneralizedGravity(model, data, q), atol=1e-9)
        assert np.allclose(s.M @ qdd + s.S @ qd + s.g, pin.rnea(model, data, q, qd, qdd), atol=1e-9)
        pin.forwardKinematics(model, data, q, qd, np.zeros(3))
        pin.updateFramePlacements(model, data)
        assert np.allclose(s.x, data.oMf[frame].translation[:2], atol=1e-9)
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        assert np.allclose(s.J, J[:2], atol=1e-9)
        acc = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        assert np.allclose(s.h, acc.linear[:2], atol=1e-9)


def test_bad_arms_are_refused():
    from torquemin.errors import UserInputError

    good = dict(link_lengths=[1, 1, 1], link_masses=[1, 1, 1], torque_limits=[1, 1, 1],
                q0=[0, 1, 1])
    for key, value in [("link_lengths", [1, -1, 1]), ("link_masses", [1, 0, 1]),
                       ("torque_limits", [1, 1, 0]), ("q0", [0, 1])]:
        with pytest.raises(UserInputError, match=key):
            PlanarArm(**{**good, key: value})
    with pytest.raises(UserInputError, match="redundancy"):
        PlanarArm(link_lengths=[1, 1], link_masses=[1, 1], torque_limits=[1, 1], q0=[0, 1])
