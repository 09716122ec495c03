import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def report_runs():
    """Every method on both report scenarios, run once per session."""
    import torquemin as tm

    out = {}
    for scenario in ("short", "long"):
        loaded = tm.load_scenario(scenario)
        for name in tm.METHODS:
            out[scenario, name] = tm.simulate(loaded.problem(), tm.make_method(name),
                                              meta={"scenario": scenario})
    return out


class FirstPart:
    """The first ``duration`` seconds [s] of a trajectory: the same reference, fewer
    steps (for slow methods in tests)."""

    def __init__(self, trajectory, duration):
        self.sample, self.duration = trajectory.sample, duration


@pytest.fixture
def first_part():
    return FirstPart
