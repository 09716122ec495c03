"""Robot models: what the arm is, its kinematics and dynamics at one state."""

from torquemin.core.model import Robot, Snapshot
from torquemin.robots.planar import PlanarArm, report_arm

__all__ = ["Robot", "Snapshot", "PlanarArm", "report_arm"]
