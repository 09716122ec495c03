"""Every key of a study file, described (unit, default, allowed values, meaning).

The companion of :mod:`torquemin.scenarios.keys` for :mod:`torquemin.sweeps.study`: the
documentation's TOML reference is rendered from these tables, and ``tests/test_keys.py``
checks that their key names equal ``study.TOP_KEYS``, ``study.MOTION_KEYS`` and the study's
``[control]`` set exactly, and that each default is what the study does without the key.
A study's ``[robot]`` table (or each of its ``[[robots]]``) is a scenario's ``[robot]``.
"""

from __future__ import annotations

from torquemin.scenarios.keys import PLANT, Key, Table

STUDY_TOP = Table("", "The file's own keys; the tables below follow them.", (
    Key("name", "", "the file's stem", "a string", "The study's name in its results."),
    Key("description", "", '""', "a string", "One line about the study.", '""'),
    Key("seed", "", "0", "an integer >= 0", "Seeds the motion generator: motion i is "
        "drawn from `numpy.random.default_rng([seed, robot index, i])`.", "0"),
    Key("robot", "", "- (one of robot, robots for random motions)", "a table",
        "One robot, exactly a scenario's `[robot]` table."),
    Key("robots", "", "-", "an array of tables `[[robots]]`", "Several robots, each a "
        "scenario's `[robot]` table with a distinct name."),
    Key("motions", "", None, "a table", "What to run: `[motions]` below."),
    Key("control", "", "dt 0.001 s, kp 10 1/s^2, kd 1 1/s", "a table", "The control loop "
        "of the random motions: `[control]` (scenarios keep their own)."),
    Key("plant", "", "the model plant", "a table", "What advances the state in every "
        "run: `[plant]` below."),
    Key("methods", "", None, "an array of tables `[[methods]]`", "Each a method `name` "
        "(`torquemin methods`) and any of its parameters; a list of values is a grid."),
))

MOTIONS = Table("motions", "Random rest-to-rest lines per robot, and shipped scenarios "
                "run as they are.", (
    Key("count", "", "0", "an integer >= 0", "Random motions per robot; motion i does not "
        "depend on count, so raising it extends a study.", "0"),
    Key("profile", "", '"bang_bang_line"', '"bang_bang_line", "quintic_line"',
        "The time law of the random lines.", '"bang_bang_line"'),
    Key("length", "m", "- (required when count > 0)", "[low, high] > 0, or one number",
        "Line length, drawn uniformly in the range."),
    Key("acceleration", "m/s^2", "- (required when count > 0)", "[low, high] > 0, or one "
        "number", "Peak path acceleration, drawn uniformly in the range."),
    Key("joint_range_deg", "deg", "the robot's joint limits, else [-180, 180]",
        "[low, high], or n such pairs", "Range of the uniformly drawn start angles "
        "(intersected with the robot's own limits)."),
    Key("min_singular_value", "m/rad", "0.1", "a number >= 0", "Smallest singular value "
        "of J allowed at a start: starts away from singular poses.", "0.1"),
    Key("workspace_margin", "m", "0", "a number >= 0", "Distance every point of the path "
        "keeps from the workspace boundary.", "0.0"),
    Key("hold", "s", "0", "a number >= 0", "Time at rest at the end point after each "
        "random motion.", "0.0"),
    Key("scenarios", "", "[]", "shipped scenario names or TOML paths", "Scenarios run as "
        "they are, beside the random motions, on the study's plant (one whose own `[plant]` "
        "sets another is refused).", "[]"),
))

STUDY_CONTROL = Table("control", "The control loop of the random motions (a scenario's "
                      "`[control]`, with defaults).", (
    Key("dt", "s", "0.001", "a number > 0", "The control step Ts.", "0.001"),
    Key("kp", "1/s^2", "10", "a number >= 0, or m numbers", "Position gain K_P.", "10.0"),
    Key("kd", "1/s", "1", "a number >= 0, or m numbers", "Velocity gain K_D.", "1.0"),
))

STUDY_PLANT = Table("plant", "What advances the state in every run of the study, random "
                    "and scenario motions alike (a listed scenario's own `[plant]` must be "
                    "the model plant or this one), with a scenario's `[plant]` keys; "
                    "`torquemin sweep --plant` replaces its kind. Part of the study's "
                    "fingerprint, so a results folder holds one plant. The optimum does not "
                    "simulate.", PLANT.keys)

#: Every table of a study file, in the order of the reference page.
STUDY_TABLES: tuple[Table, ...] = (STUDY_TOP, MOTIONS, STUDY_CONTROL, STUDY_PLANT)

__all__ = ["STUDY_TABLES", "STUDY_TOP", "MOTIONS", "STUDY_CONTROL", "STUDY_PLANT"]
