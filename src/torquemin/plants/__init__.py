"""Plants: what turns a step's command into the next state.

The default :class:`EulerPlant` is the report's own integration of the method's joint
acceleration (eq. 9). Independent physics engines (MuJoCo) live beside it and apply the
method's torque instead.
"""

from torquemin.plants.base import EulerPlant, Plant
from torquemin.plants.factory import PLANTS, make_plant

__all__ = ["Plant", "EulerPlant", "PLANTS", "make_plant"]
