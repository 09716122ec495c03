"""The report's findings (spec, last section) as assertions on the two scenarios."""

import numpy as np
import pytest

import torquemin as tm

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def m(report_runs):
    return {key: tm.metrics(r) for key, r in report_runs.items()}


def peak(m, scenario, method, joint):
    return m[scenario, method]["peak_abs_torque"][joint]


LIMITS = [54.0, 24.0, 6.0]


def test_runs_finish_without_breakdown(m):
    for key, values in m.items():
        assert values["error"] is None, key
        assert values["steps"] == (634 if key[0] == "short" else 1824)


def test_short_mtn_and_mbp_exceed_joint3_while_ptr_stays_inside(m):
    for method in ("mtn", "mbp"):
        assert peak(m, "short", method, 2) > 1.3 * LIMITS[2]
        # ... while using little of joints 1 and 2
        assert peak(m, "short", method, 0) < 0.2 * LIMITS[0]
        assert peak(m, "short", method, 1) < 0.5 * LIMITS[1]
    assert max(m["short", "ptr"]["over_limit_fraction"]) == 0.0
    # PTR and MTNB use joint 3 (almost) fully
    assert peak(m, "short", "ptr", 2) > 0.95 * LIMITS[2]
    assert peak(m, "short", "mtnb", 2) > 0.9 * LIMITS[2]


def test_long_mtnb_torques_are_several_times_the_limit(m):
    ratio = np.array(m["long", "mtnb"]["peak_abs_torque"]) / LIMITS
    assert ratio.max() > 3


def test_long_mtn_whips_while_the_damped_methods_come_to_rest(m):
    assert m["long", "mtn"]["final_joint_speed_norm"] > 2.0
    for method in ("mtnd", "mbpd"):
        assert m["long", method]["final_joint_speed_norm"] < 0.05


def test_long_mbp_exceeds_joint2_briefly(m):
    over = m["long", "mbp"]["over_limit_fraction"]
    assert 0 < over[1] < 0.1
    assert over[0] == 0 and over[2] == 0


def test_long_ptr_stays_in_bounds_and_ends_moving(m):
    assert max(m["long", "ptr"]["over_limit_fraction"]) == 0.0
    assert 1.0 < m["long", "ptr"]["final_joint_speed_norm"] < 3.0


def test_damping_changes_little_on_short(report_runs):
    for plain, damped in (("mtn", "mtnd"), ("mbp", "mbpd")):
        a, b = report_runs["short", plain].tau, report_runs["short", damped].tau
        assert np.abs(a - b).max() < 0.15 * np.abs(a).max()


def test_tracking_error_is_small_for_all_but_mtnb(m):
    for (scenario, method), values in m.items():
        if method != "mtnb":
            assert values["max_tracking_error"] < 2e-3, (scenario, method)


def test_no_method_is_both_bounded_and_at_rest_on_long(m):
    """The report's conclusion, for the report's six methods."""
    for method in ("mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd"):
        values = m["long", method]
        bounded = max(values["over_limit_fraction"]) == 0
        at_rest = values["final_joint_speed_norm"] < 0.05
        assert not (bounded and at_rest), method
