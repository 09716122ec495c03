"""Your own URDF robot: a 3-link arm written here as URDF text, its end effector on a
straight line, three methods compared. Needs ``torquemin[pinocchio]``.

Run: ``python examples/own_urdf_robot.py``.
"""

import tempfile
from pathlib import Path

import numpy as np

import torquemin as tm
from torquemin.robots.pinocchio import load_urdf


def link(i: int, length: float, mass: float) -> str:
    inertia = mass * length**2 / 12  # a uniform rod [kg m^2]
    return f"""
  <link name="link{i}">
    <inertial><origin xyz="{length / 2} 0 0"/><mass value="{mass}"/>
      <inertia ixx="1e-4" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="joint{i}" type="revolute">
    <parent link="{'base' if i == 1 else f'link{i - 1}'}"/><child link="link{i}"/>
    <origin xyz="{0.0 if i == 1 else 0.4} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="{40.0 / i}" velocity="3"/>
  </joint>"""


urdf = ('<robot name="arm3"><link name="base"/>'
        + "".join(link(i, 0.4, 2.0) for i in (1, 2, 3))
        + '<link name="tip"/><joint name="tip_joint" type="fixed"><parent link="link3"/>'
          '<child link="tip"/><origin xyz="0.4 0 0"/></joint></robot>')
path = Path(tempfile.mkdtemp()) / "arm3.urdf"
path.write_text(urdf)

# A horizontal arm (gravity along -z, the joints about z) with a planar task.
robot = load_urdf(path, frame="tip", task="planar", q0=np.deg2rad([20.0, 60.0, -40.0]))
start = robot.task_value(robot.q0)
line = tm.QuinticLine(start, np.array([-0.2, 0.1]), 1.0)  # by (-0.2, 0.1) m in 1 s
problem = tm.Problem(robot=robot, trajectory=line, dt=0.001, kp=10.0 * np.eye(2),
                     kd=1.0 * np.eye(2))
for name in ("mtn", "mtnd", "mbpbr"):
    values = tm.metrics(tm.simulate(problem, tm.make_method(name), hold=0.3))
    print(f"{name:6s} peak |tau|/limit = {values['peak_normalised_torque']:.2f}, "
          f"final ||qd|| = {values['final_joint_speed_norm']:.3f} rad/s, "
          f"max error = {values['max_tracking_error'] * 1e3:.2f} mm")
