"""Plants by name: what the CLI's ``--plant`` and a scenario's ``[plant]`` choose."""

from __future__ import annotations

from typing import Any

from torquemin.errors import UserInputError
from torquemin.plants.base import EulerPlant, Plant

#: Plant names: ``model`` is the report's eq. 9 on the method's own model.
PLANTS = ("model", "mujoco")
#: Integrators of the MuJoCo plant (see :mod:`torquemin.plants.mujoco`); first = default.
MUJOCO_INTEGRATORS = ("rk4", "euler", "implicitfast", "eq9")


def make_plant(kind: str, robot: Any, dt: float, *, integrator: str | None = None,
               field: str = "plant") -> Plant:
    """The plant called ``kind`` for ``robot`` at step ``dt`` [s]."""
    if kind in ("model", "euler"):
        if integrator is not None:
            raise UserInputError("only the mujoco plant takes an integrator",
                                 field="plant.integrator")
        return EulerPlant()
    if kind == "mujoco":
        from torquemin.plants.mujoco import MujocoPlant

        return MujocoPlant(robot, dt, integrator or MUJOCO_INTEGRATORS[0])
    raise UserInputError(f"got {kind!r}; allowed: {', '.join(PLANTS)}", field=field)
