"""One call from a scenario and a method name to a result: what the CLI and the
studies run."""

from __future__ import annotations

from typing import Any

from torquemin.methods.registry import make_method
from torquemin.result import Result
from torquemin.scenarios import Scenario, load_scenario
from torquemin.simulate import simulate


def run_scenario(scenario: Scenario | str, method: str, params: dict[str, Any] | None = None,
                 *, plant=None) -> Result:
    """Simulate ``method`` (by name, with ``params`` over its defaults) on ``scenario``
    (a :class:`Scenario`, a shipped name or a TOML path)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    stepper = make_method(method, **(params or {}))
    return simulate(scenario.problem(), stepper, hold=scenario.hold, plant=plant,
                    meta={"scenario": scenario.name})
