"""Every key of a scenario file, described: its unit, default, allowed values and meaning.

This is data, not validation: :mod:`torquemin.scenarios.schema` checks a file, this
module says what each key means, and the documentation site renders its TOML reference
from it. ``tests/test_keys.py`` holds the two together: the key names of each
:class:`Table` here equal the schema's allowed sets exactly, so a key added to the schema
without a description fails the suite, and every documented default is checked to be
what the schema does when the key is left out.

The study file's keys are described the same way in :mod:`torquemin.sweeps.keys`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Key:
    """One key of a TOML table.

    ``unit``: the SI unit of the value (``""`` for a name, a flag or a count);
    ``default``: what applies when the key is left out, as text (``None``: the key is
    required; ``"-"``: none, the key is optional and without it the feature is off);
    ``allowed``: the values accepted, as text; ``default_toml``: the default as a TOML
    value when it is one, so the test can check that writing it changes nothing.
    """

    name: str
    unit: str
    default: str | None
    allowed: str
    description: str
    default_toml: str | None = None


@dataclass(frozen=True)
class Table:
    """One TOML table: ``name`` as written in the file (``""`` for the top level),
    ``variant`` where the keys depend on a kind (``[robot]`` with ``kind = "urdf"``)."""

    name: str
    description: str
    keys: tuple[Key, ...]
    variant: str = ""

    @property
    def key_names(self) -> set[str]:
        return {k.name for k in self.keys}

    @property
    def title(self) -> str:
        head = f"[{self.name}]" if self.name else "top level"
        return f"{head} (kind = \"{self.variant}\")" if self.variant else head


TOP = Table("", "The file's own keys; the tables below follow them.", (
    Key("name", "", "the file's stem", "a string", "The scenario's name in results and "
        "figures."),
    Key("description", "", '""', "a string", "One line shown by `torquemin scenarios`.",
        '""'),
    Key("robot", "", None, "a table", "The robot: `[robot]` below."),
    Key("trajectory", "", None, "a table", "The desired task motion: `[trajectory]`."),
    Key("control", "", None, "a table", "The control loop: `[control]`."),
    Key("plant", "", "the model plant", "a table", "What advances the state: `[plant]`."),
))

ROBOT_PLANAR = Table("robot", "The analytic n-link planar arm of the report (uniform rods "
                     "unless `link_com`/`link_inertia` are given); the task is the "
                     "end-effector position (x, y), m = 2.", (
    Key("kind", "", None, '"planar", "urdf"', "The robot backend."),
    Key("name", "", '"planar nR arm"', "a string", "The robot's name in results."),
    Key("link_lengths", "m", None, "n >= 2 numbers > 0", "Length of each link; the number "
        "of entries is the number of joints n."),
    Key("link_masses", "kg", None, "n numbers > 0", "Mass of each link."),
    Key("link_com", "m", "mid-link (l/2)", "n numbers", "Distance of each link's centre of "
        "mass from its joint."),
    Key("link_inertia", "kg m^2", "m l^2 / 12 (a uniform rod)", "n numbers",
        "Each link's moment of inertia about its centre of mass."),
    Key("gravity", "m/s^2", "[0, 0] (a horizontal plane)", "2 numbers, or 0",
        "Gravity in the plane of motion.", "[0.0, 0.0]"),
    Key("torque_limits", "N m", None, "n numbers > 0", "Symmetric limits: joint i's "
        "torque is bounded by +-torque_limits[i]."),
    Key("q0_deg", "deg", None, "n numbers", "Start configuration (at rest); must not be "
        "singular (smallest singular value of J >= 1e-6)."),
    Key("position_limits_deg", "deg", "-", "n [low, high] pairs, low < high (inf: none)",
        "Joint position limits; the bounded methods keep them hard (with a braking bound), "
        "q0_deg must lie inside."),
    Key("velocity_limits", "rad/s", "-", "n numbers > 0 (inf: none)", "Joint speed "
        "limits; the bounded methods keep the next velocity inside them."),
), variant="planar")

ROBOT_URDF = Table("robot", "Any URDF arm through Pinocchio (extra `torquemin[pinocchio]`), "
                   "by name or file; give exactly one of `robot` and `urdf`.", (
    Key("kind", "", None, '"planar", "urdf"', "The robot backend."),
    Key("name", "", "the robot's or file's name", "a string", "The robot's name in "
        "results."),
    Key("robot", "", "-", "panda, ur3, ur5, ur10, kinova, xarm7, z1 "
        "(`torquemin.robots.pinocchio.INSTALLED`)", "An installed robot of "
        "example-robot-data, by name."),
    Key("urdf", "", "-", "a path", "A URDF file; a relative path is read from the "
        "scenario's folder."),
    Key("frame", "", "per robot (e.g. panda_hand_tcp, tool0)", "a frame of the model",
        "The end-effector frame; a bad name lists the frames."),
    Key("task", "", '"position"', '"planar" (m = 2), "position" (m = 3), "pose" (m = 6)',
        "What the frame must follow: world x, y; the 3-D position; position and the start "
        "orientation.", '"position"'),
    Key("gravity", "m/s^2", "[0, 0, -9.81]", "3 numbers, or 0", "Gravity in world axes.",
        "[0.0, 0.0, -9.81]"),
    Key("torque_limits", "N m", "the URDF's effort limits", "n numbers > 0",
        "Symmetric torque limits."),
    Key("q0_deg", "deg", "per robot, else zero", "n numbers", "Start configuration "
        "(at rest)."),
    Key("locked_joints", "", "joints named *finger* or *gripper*", "a list of joint names",
        "Joints held at zero (a reduced model)."),
    Key("position_limits_deg", "deg", "the URDF's joint limits (continuous joints: none)",
        "n [low, high] pairs, low < high (inf: none)", "Joint position limits; q0_deg must "
        "lie inside."),
    Key("velocity_limits", "rad/s", "the URDF's velocity limits (a joint without one: none, "
        "said once)", "n numbers > 0 (inf: none)", "Joint speed limits."),
), variant="urdf")

TRAJECTORY = Table("trajectory", "A rest-to-rest straight line of the task from the start "
                   "point (the task value at `q0_deg`).", (
    Key("kind", "", None, '"bang_bang_line", "quintic_line"', "The time law: constant "
        "acceleration then constant deceleration, or a minimum-jerk quintic."),
    Key("displacement", "m", None, "m numbers (one per task axis)", "End point minus "
        "start point."),
    Key("acceleration", "m/s^2", "- (bang_bang_line: required)", "one number > 0, or one "
        "per axis", "Peak acceleration per axis; with displacement it fixes the duration. "
        "Only for bang_bang_line."),
    Key("duration", "s", "- (quintic_line: required)", "a number > 0", "Time of the "
        "motion. Only for quintic_line."),
    Key("hold", "s", "0", "a number >= 0", "Time at rest at the end point after the "
        "motion, simulated too.", "0.0"),
))

CONTROL = Table("control", "The control loop: step and task-space feedback gains, "
                "`xdd = xdd_d + K_D (xd_d - xd) + K_P (x_d - x)`.", (
    Key("dt", "s", None, "a number > 0, <= duration / 10", "The control step Ts."),
    Key("kp", "1/s^2", None, "a number >= 0 (K_P = kp I), or m numbers (a diagonal)",
        "Position gain."),
    Key("kd", "1/s", None, "a number >= 0 (K_D = kd I), or m numbers (a diagonal)",
        "Velocity gain."),
))

PLANT = Table("plant", "What turns each step's command into the next state "
              "(`torquemin.plants.PLANTS`).", (
    Key("kind", "", '"model"', '"model", "mujoco"', "model: the report's eq. 9 on the "
        "method's own model; mujoco: MuJoCo applies the torque to an independent model "
        "(extra `torquemin[mujoco]`).", '"model"'),
    Key("integrator", "", '"rk4" (mujoco)', '"rk4", "euler", "implicitfast", "eq9" '
        "(mujoco only)", "MuJoCo's integration of the step: rk4 with the torque held, "
        "semi-implicit Euler, implicitfast, or MuJoCo's dynamics integrated by eq. 9."),
))

#: Every table of a scenario file, in the order of the reference page.
SCENARIO_TABLES: tuple[Table, ...] = (TOP, ROBOT_PLANAR, ROBOT_URDF, TRAJECTORY, CONTROL,
                                      PLANT)
#: The ``[robot]`` tables by ``kind`` (the keys of ``schema.ROBOT_KINDS``).
ROBOT_TABLES: dict[str, Table] = {t.variant: t for t in (ROBOT_PLANAR, ROBOT_URDF)}

__all__ = ["Key", "Table", "SCENARIO_TABLES", "ROBOT_TABLES", "TOP", "ROBOT_PLANAR",
           "ROBOT_URDF", "TRAJECTORY", "CONTROL", "PLANT"]
