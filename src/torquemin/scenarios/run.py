"""One call from a scenario and a method name to a result: what the CLI and the
studies run."""

from __future__ import annotations

from typing import Any

from torquemin.errors import MethodError
from torquemin.methods.registry import make_method
from torquemin.plants import Plant, make_plant
from torquemin.core.result import Result
from torquemin.scenarios import Scenario, load_scenario
from torquemin.simulate import simulate


def scenario_plant(scenario: Scenario, plant: Plant | str | None = None) -> Plant:
    """The plant of a run: ``plant`` if it is a plant object; the plant called ``plant``
    (``"model"`` or ``"mujoco"``, with the scenario's options when the scenario names
    the same kind); else the scenario's own ``[plant]``."""
    if plant is not None and not isinstance(plant, str):
        return plant
    kind = scenario.plant if plant is None else plant
    options = scenario.plant_options if kind == scenario.plant else {}
    return make_plant(kind, scenario.robot, scenario.dt, field="--plant", **options)


def run_scenario(scenario: Scenario | str, method: str, params: dict[str, Any] | None = None,
                 *, plant: Plant | str | None = None) -> Result:
    """Simulate ``method`` (by name, with ``params`` over its defaults) on ``scenario``
    (a :class:`Scenario`, a shipped name or a TOML path). ``plant``: a plant object, a
    plant name (``"model"``, ``"mujoco"``), or ``None`` for the scenario's choice."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if params is not None and not isinstance(params, dict):
        raise MethodError(f"must be a dict of method parameters, got {type(params).__name__}",
                          field="params")
    stepper = make_method(method, **(params or {}))
    plant = scenario_plant(scenario, plant)
    meta = {"scenario": scenario.name}
    integrator = getattr(plant, "integrator", None)
    if integrator:
        meta["plant_integrator"] = integrator
    return simulate(scenario.problem(), stepper, hold=scenario.hold, plant=plant, meta=meta)
