"""The MuJoCo plant: the method's torques applied to an independent MuJoCo model of the
report's arm, against the report's own Euler integration. Needs ``torquemin[mujoco]``.

Run: ``python examples/mujoco_plant.py``.
"""

import numpy as np

import torquemin as tm

scenario = tm.load_scenario("short")
for plant in ("model", "mujoco"):
    result = tm.run_scenario(scenario, "mbpd", plant=plant)
    values = tm.metrics(result)
    print(f"{plant:6s} max tracking error = {values['max_tracking_error'] * 1e3:.3f} mm, "
          f"final ||qd|| = {values['final_joint_speed_norm']:.4f} rad/s")
    if result.qdd_realised is not None:  # only an independent plant has one [rad/s^2]
        gap = np.abs(result.qdd_realised - result.qdd).max()
        print(f"       commanded vs realised joint acceleration: {gap:.3g} rad/s^2 at most")
