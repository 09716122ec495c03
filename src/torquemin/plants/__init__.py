"""Plants: what turns a step's command into the next state, and the one registry of them.

The default :class:`EulerPlant` is the report's own integration of the method's joint
acceleration (eq. 9). Independent physics engines (MuJoCo, :mod:`torquemin.plants.mujoco`)
live beside it and apply the method's torque instead. Each backend owns its vocabulary
(e.g. MuJoCo's integrators); :data:`PLANTS` lists every plant once, and the scenario
schema and the CLI read their choices from it.

To add a plant: write a module with a class meeting :class:`Plant` (import its heavy
package lazily through :func:`torquemin._optional.require`) and add one
:class:`PlantKind` to :data:`PLANTS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from torquemin.errors import UserInputError
from torquemin.plants import mujoco
from torquemin.plants.base import EulerPlant, Plant


@dataclass(frozen=True)
class PlantKind:
    """One plant backend: ``build(robot, dt [s], integrator)`` makes it;
    ``integrators`` are the integrator names it takes (the first the default; empty
    when it takes none)."""

    name: str
    description: str
    build: Callable[[Any, float, str | None], Plant]
    integrators: tuple[str, ...] = ()


def _euler(robot: Any, dt: float, integrator: str | None) -> Plant:
    return EulerPlant()


def _mujoco(robot: Any, dt: float, integrator: str | None) -> Plant:
    return mujoco.MujocoPlant(robot, dt, integrator or mujoco.INTEGRATORS[0])


#: The plants by name: ``model`` is the report's eq. 9 on the method's own model.
PLANTS: dict[str, PlantKind] = {
    "model": PlantKind("model", "the report's Euler integration (eq. 9) of the commanded "
                       "acceleration on the method's own model", _euler),
    "mujoco": PlantKind("mujoco", "MuJoCo applies the commanded torque to an independent "
                        "model of the robot (extra torquemin[mujoco])", _mujoco,
                        mujoco.INTEGRATORS),
}
#: Other names accepted for a plant.
ALIASES = {"euler": "model"}


def make_plant(kind: str, robot: Any, dt: float, *, integrator: str | None = None,
               field: str = "plant") -> Plant:
    """The plant called ``kind`` (a key of :data:`PLANTS`) for ``robot`` at step ``dt``
    [s], with ``integrator`` where the plant takes one."""
    entry = PLANTS.get(ALIASES.get(kind, kind))
    if entry is None:
        raise UserInputError(f"got {kind!r}; allowed: {', '.join(PLANTS)}", field=field)
    if integrator is not None and not entry.integrators:
        takers = [name for name, k in PLANTS.items() if k.integrators]
        raise UserInputError(f"only the {' and '.join(takers)} plant takes an integrator",
                             field="plant.integrator")
    return entry.build(robot, dt, integrator)


__all__ = ["Plant", "EulerPlant", "PlantKind", "PLANTS", "ALIASES", "make_plant"]
