"""Study tables the sweep tests share: the report's 3R arm and a few short motions."""

#: The report's 3R arm as a study's [robot] table (the values of scenarios/short.toml).
ROBOT = {"kind": "planar", "name": "report 3R arm", "link_lengths": [1.0, 1.0, 1.0],
         "link_masses": [10.0, 10.0, 10.0], "gravity": [0.0, 0.0],
         "torque_limits": [54.0, 24.0, 6.0], "q0_deg": [-45.0, 135.0, -135.0]}
#: Three short random reaching motions and a coarse control step: fast studies.
MOTIONS = {"count": 3, "length": [0.03, 0.08], "acceleration": [2.0, 3.0],
           "joint_range_deg": [-170, 170], "min_singular_value": 0.2,
           "workspace_margin": 0.05}
CONTROL = {"dt": 0.002, "kp": 10.0, "kd": 1.0}
