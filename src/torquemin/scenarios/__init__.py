"""The report's experiments as data, and loading of users' scenario files."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from torquemin.errors import ScenarioError
from torquemin.scenarios.schema import Scenario, read_scenario_file, scenario_from_dict

__all__ = ["Scenario", "load_scenario", "list_scenarios", "scenario_from_dict"]


def _packaged() -> dict[str, Path]:
    folder = resources.files(__name__)
    return {p.name[:-5]: Path(str(p)) for p in folder.iterdir() if p.name.endswith(".toml")}


def list_scenarios() -> dict[str, str]:
    """Shipped scenario names and their one-line descriptions."""
    import tomllib

    out = {}
    for name, path in sorted(_packaged().items(), key=lambda kv: (kv[0] not in ("short", "long"), kv[0])):
        out[name] = tomllib.loads(path.read_text()).get("description", "")
    return out


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """A shipped scenario by name (``short``, ``long``, ...) or a TOML file by path."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ScenarioError(f"must be a scenario name or a path, got "
                            f"{type(name_or_path).__name__}", field="scenario")
    packaged = _packaged()
    key = str(name_or_path)
    if key in packaged:
        return read_scenario_file(packaged[key])
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ScenarioError(f"no scenario file {path}", field="scenario")
        return read_scenario_file(path)
    raise ScenarioError(f"unknown scenario {key!r}; allowed: {', '.join(sorted(packaged))}, "
                        "or a path to a .toml file", field="scenario")
