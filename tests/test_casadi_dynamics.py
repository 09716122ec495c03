"""CasADi dynamics against Pinocchio: RNEA, gravity, frame placement and CRBA.

Run ``python test_casadi_dynamics.py`` to print the maximum errors per robot.
"""
from __future__ import annotations

import numpy as np
import pytest

cs = pytest.importorskip("casadi")
pin = pytest.importorskip("pinocchio")

from torquemin.robots.casadi_dynamics import (CasadiDynamics, KinematicTree,  # noqa: E402
                                              casadi_dynamics)
from torquemin.robots.pinocchio import installed_robot, prepare_urdf  # noqa: E402

PLANAR_URDF = """<robot name="planar2">
  <link name="base"/>
  <link name="link1"><inertial><origin xyz="0.25 0 0" rpy="0 0 0"/><mass value="2.0"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.042"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="1.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.021"/></inertial></link>
  <link name="end_effector"/>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="50" lower="-10" upper="10" velocity="5"/></joint>
  <joint name="joint2" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="30" velocity="5"/></joint>
  <joint name="ee_joint" type="fixed"><parent link="link2"/><child link="end_effector"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/></joint>
</robot>"""


def frame_id(model, name: str) -> int:
    """The frame called ``name``, a link's frame before a joint's (as torquemin picks)."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    rank = {pin.FrameType.BODY: 0, pin.FrameType.FIXED_JOINT: 1}
    return min(matches, key=lambda i: rank.get(model.frames[i].type, 2))


def build(text: str, frame: str):
    """``(model, frame_id)`` of a URDF text, prepared as torquemin prepares it."""
    model = pin.buildModelFromXML(prepare_urdf(text))
    return model, frame_id(model, frame)


def load(name: str):
    """``(model, frame_id)`` of a robot through torquemin's own loader (fingers locked),
    or ``"planar2"``, the 2-link URDF above (its second joint continuous)."""
    if name == "planar2":
        return build(PLANAR_URDF, "end_effector")
    robot = installed_robot(name)
    return robot.model, robot.frame_id

STATES = 20
TOL = 1e-9


def states(n: int, seed: int, count: int = STATES) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-5, 5, n))
            for _ in range(count)]


def scaled(value: np.ndarray, reference: np.ndarray) -> float:
    """``max |value - reference| / (1 + |reference|)``."""
    reference = np.asarray(reference, float)
    value = np.asarray(value, float).reshape(reference.shape)
    return float(np.max(np.abs(value - reference) / (1.0 + np.abs(reference))))


def errors(model: pin.Model, frame_id: int, dyn: CasadiDynamics, seed: int = 0,
           count: int = STATES) -> dict[str, float]:
    """The largest scaled errors of every function over ``count`` random states."""
    data = model.createData()
    out = dict.fromkeys(["rnea", "gravity", "nle", "position", "rotation", "mass"], 0.0)
    for q, v, a in states(model.nv, seed, count):
        worst = {
            "rnea": scaled(dyn.rnea(q, v, a), pin.rnea(model, data, q, v, a)),
            "gravity": scaled(dyn.gravity(q), pin.computeGeneralizedGravity(model, data, q)),
            "nle": scaled(dyn.nonlinear_effects(q, v), pin.nonLinearEffects(model, data, q, v)),
        }
        pin.framesForwardKinematics(model, data, q)
        oMf = data.oMf[frame_id]
        worst["position"] = scaled(dyn.frame_position(q), oMf.translation)
        worst["rotation"] = scaled(dyn.frame_rotation(q), oMf.rotation)
        M = np.array(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T
        worst["mass"] = scaled(dyn.mass_matrix(q), M)
        for key, value in worst.items():
            out[key] = max(out[key], value)
    return out


# ---------------------------------------------------------------- models
def random_se3(rng: np.random.Generator, scale: float = 0.3) -> pin.SE3:
    rotation = pin.Quaternion(rng.normal(size=4)).normalized().matrix()
    return pin.SE3(rotation, rng.uniform(-scale, scale, 3))


def random_inertia(rng: np.random.Generator) -> pin.Inertia:
    A = rng.normal(size=(3, 3))
    return pin.Inertia(float(rng.uniform(0.5, 3.0)), rng.uniform(-0.2, 0.2, 3),
                       0.05 * (A @ A.T) + 0.01 * np.eye(3))


def every_joint_model() -> tuple[pin.Model, int]:
    """A branching tree with every supported joint type, random placements, inertias,
    armature and a tilted gravity; the frame is on a side branch."""
    rng = np.random.default_rng(7)
    axis = rng.normal(size=3)
    joints = [  # (parent, joint)
        (0, pin.JointModelRZ()),
        (1, pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis))),
        (2, pin.JointModelPX()),
        (3, pin.JointModelRY()),
        (2, pin.JointModelPY()),  # a second child of joint 2
        (5, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8]))),
        (6, pin.JointModelRX()),
        (1, pin.JointModelPZ()),  # a third branch
    ]
    model = pin.Model()
    for k, (parent, joint) in enumerate(joints):
        jid = model.addJoint(parent, joint, random_se3(rng), f"joint{k + 1}")
        model.appendBodyToJoint(jid, random_inertia(rng), pin.SE3.Identity())
    model.armature = rng.uniform(0.0, 0.2, model.nv)
    model.gravity = pin.Motion(np.array([1.0, -2.0, -9.0]), np.zeros(3))
    frame = model.addFrame(pin.Frame("tip", 7, random_se3(rng), pin.FrameType.OP_FRAME))
    return model, frame


ROBOTS = ["panda", "ur5", "xarm7", "planar2"]


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request) -> tuple[str, pin.Model, int, CasadiDynamics]:
    model, frame_id = load(request.param)
    return request.param, model, frame_id, CasadiDynamics.from_model(model, frame_id)


# ---------------------------------------------------------------- against pinocchio
@pytest.mark.parametrize("key", ["rnea", "gravity", "nle", "position", "rotation", "mass"])
def test_matches_pinocchio(robot, key):
    name, model, frame_id, dyn = robot
    assert errors(model, frame_id, dyn)[key] < TOL, name


def test_reduced_panda_is_the_arm():
    model, frame_id = load("panda")
    assert model.nv == 7 and model.frames[frame_id].name == "panda_hand_tcp"
    assert not any("finger" in str(name) for name in model.names)


def test_every_joint_type_branching_tree_and_armature():
    model, frame_id = every_joint_model()
    dyn = CasadiDynamics.from_model(model, frame_id)
    worst = errors(model, frame_id, dyn, seed=3)
    assert max(worst.values()) < TOL, worst
    # frames on the world and on the other branch
    world = model.addFrame(pin.Frame("fixed", 0, random_se3(np.random.default_rng(1)),
                                     pin.FrameType.OP_FRAME))
    data = model.createData()  # after addFrame: data.oMf must have a slot for it
    dyn = CasadiDynamics.from_model(model)
    for q, _, _ in states(model.nv, 5, 5):
        pin.framesForwardKinematics(model, data, q)
        for fid in (world, model.nframes - 2, 0):
            R, p = dyn.frame_placement_expr(cs.DM(q), fid)
            assert scaled(R, data.oMf[fid].rotation) < TOL
            assert scaled(p, data.oMf[fid].translation) < TOL


def test_mx_functions_agree():
    model, frame_id = every_joint_model()
    dyn = CasadiDynamics.from_model(model, frame_id, symbolic="MX")
    assert dyn.rnea.is_a("MXFunction")
    worst = errors(model, frame_id, dyn, seed=4, count=5)
    assert max(worst.values()) < TOL, worst


def test_zero_tol_zero_is_exact_too():
    model, frame_id = load("panda")
    dyn = CasadiDynamics.from_model(model, frame_id, zero_tol=0.0)
    assert max(errors(model, frame_id, dyn, seed=2, count=5).values()) < TOL


def test_planar_arm_closed_form():
    """Two links along x, joints about z, in-plane gravity: the textbook formulas."""
    model, frame_id = build(PLANAR_URDF, "end_effector")
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    dyn = casadi_dynamics(model, frame_id)
    m1, m2, c1, c2, l1, l2, I1, I2 = 2.0, 1.5, 0.25, 0.2, 0.5, 0.4, 0.042, 0.021
    for q, v, a in states(2, 9):
        c = np.cos(q[1])
        M = np.array([[I1 + I2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * c),
                       I2 + m2 * (c2**2 + l1 * c2 * c)],
                      [I2 + m2 * (c2**2 + l1 * c2 * c), I2 + m2 * c2**2]])
        hs = -m2 * l1 * c2 * np.sin(q[1])
        cor = np.array([hs * (2 * v[0] * v[1] + v[1]**2), -hs * v[0]**2])
        g = 9.81 * np.array([(m1 * c1 + m2 * l1) * np.cos(q[0]) + m2 * c2 * np.cos(q.sum()),
                             m2 * c2 * np.cos(q.sum())])
        assert scaled(dyn.mass_matrix(q), M) < TOL
        assert scaled(dyn.rnea(q, v, a), M @ a + cor + g) < TOL
        tip = [l1 * np.cos(q[0]) + l2 * np.cos(q.sum()), l1 * np.sin(q[0]) + l2 * np.sin(q.sum()), 0]
        assert scaled(dyn.frame_position(q), tip) < TOL
    assert max(errors(model, frame_id, dyn).values()) < TOL


# ---------------------------------------------------------------- symbolic use
def test_expressions_inline_and_differentiate():
    model, frame_id = load("ur5")
    dyn = CasadiDynamics.from_model(model, frame_id)
    q, v, a = (cs.SX.sym(s, model.nv) for s in "qva")
    tau = dyn.rnea_expr(q, v, a)
    M = cs.Function("M_from_jac", [q], [cs.jacobian(tau, a)])
    data = model.createData()
    for qn, vn, an in states(model.nv, 11, 3):
        Mp = np.array(pin.crba(model, data, qn))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        assert scaled(M(qn), Mp) < TOL
        # dtau/dq against pinocchio's analytical derivatives
        dq, _, _ = pin.computeRNEADerivatives(model, data, qn, vn, an)
        J = cs.Function("dtau_dq", [q, v, a], [cs.jacobian(tau, q)])
        assert scaled(J(qn, vn, an), dq) < 1e-8
        # the same graph on MX symbols and on numbers
        assert scaled(dyn.rnea_expr(cs.DM(qn), cs.DM(vn), cs.DM(an)),
                      pin.rnea(model, data, qn, vn, an)) < TOL
    qm = cs.MX.sym("q", model.nv)
    f = cs.Function("g_mx", [qm], [dyn.rnea(qm, cs.MX.zeros(model.nv), cs.MX.zeros(model.nv))])
    assert scaled(f(qn), pin.computeGeneralizedGravity(model, data, qn)) < TOL


def test_function_signatures():
    model, frame_id = load("panda")
    dyn = CasadiDynamics.from_model(model, frame_id)
    assert dyn.n == 7 and dyn.rnea.is_a("SXFunction")
    assert dyn.rnea.name_in() == ["q", "v", "a"] and dyn.rnea.name_out() == ["tau"]
    assert dyn.gravity.size_out(0) == (7, 1)
    assert dyn.frame_position.size_out(0) == (3, 1)
    assert dyn.frame_rotation.size_out(0) == (3, 3)
    assert dyn.mass_matrix.size_out(0) == (7, 7)
    assert dyn.rnea is dyn.rnea  # built once
    assert "panda_hand_tcp" in repr(dyn)
    assert KinematicTree.from_model(model).joint_names[0] == "panda_joint1"


# ---------------------------------------------------------------- errors
def test_unsupported_joint_is_named():
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "shoulder")
    model.addJoint(1, pin.JointModelSpherical(), pin.SE3.Identity(), "wrist_ball")
    with pytest.raises(ValueError, match="'wrist_ball'.*JointModelSpherical"):
        CasadiDynamics.from_model(model)


def test_raw_continuous_joint_is_rejected():
    """Without torquemin's URDF preparation a continuous joint has two coordinates."""
    model = pin.buildModelFromXML(PLANAR_URDF)
    with pytest.raises(ValueError, match="'joint2'.*JointModelRUBZ"):
        CasadiDynamics.from_model(model)


def test_bad_arguments():
    model, frame_id = load("planar2")
    with pytest.raises(ValueError, match="symbolic"):
        CasadiDynamics.from_model(model, symbolic="XX")
    with pytest.raises(ValueError, match="frame_id"):
        CasadiDynamics.from_model(model, frame_id=10_000)
    dyn = CasadiDynamics.from_model(model)
    with pytest.raises(ValueError, match="no frame_id"):
        dyn.frame_position
    with pytest.raises(ValueError, match="shape"):
        dyn.rnea_expr(cs.SX.sym("q", 3))
    with pytest.raises(ValueError, match="no joint"):
        CasadiDynamics.from_model(pin.Model())


if __name__ == "__main__":
    rows = [(name, *load(name)) for name in ROBOTS] + [("every-joint", *every_joint_model())]
    for name, model, frame_id in rows:
        worst = errors(model, frame_id, CasadiDynamics.from_model(model, frame_id))
        print(f"{name:12s}", "  ".join(f"{k} {v:.1e}" for k, v in worst.items()))
