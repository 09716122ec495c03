import numpy as np
import pytest

from torquemin.errors import UserInputError
from torquemin.core.trajectories import BangBangLine, QuinticLine


@pytest.mark.parametrize("make", [
    lambda: BangBangLine.from_acceleration([1.0, -0.5], [0.2, 0.2], [2.0, 2.0]),
    lambda: QuinticLine(start=[1.0, -0.5], displacement=[0.3, -0.1], duration=0.8),
])
def test_derivatives_and_rest_outside(make):
    traj = make()
    T, eps = traj.duration, 1e-6
    for t in np.linspace(0.01, T - 0.01, 17):
        x, xd, xdd = traj.sample(t)
        xp, xm = traj.sample(t + eps), traj.sample(t - eps)
        assert np.allclose(xd, (xp[0] - xm[0]) / (2 * eps), atol=1e-6)
        if abs(t - T / 2) > 2 * eps:
            assert np.allclose(xdd, (xp[1] - xm[1]) / (2 * eps), atol=1e-5)
    for t in (-1.0, -1e-9):
        x, xd, xdd = traj.sample(t)
        assert np.allclose(x, traj.start) and not xd.any() and not xdd.any()
    x, xd, xdd = traj.sample(T + 0.5)
    assert np.allclose(x, traj.end) and not xd.any() and not xdd.any()


def test_report_durations():
    short = BangBangLine.from_acceleration([0, 0], [0.2, 0.2], 2.0)
    long = BangBangLine.from_acceleration([0, 0], [0.83, 0.83], 1.0)
    assert short.duration == pytest.approx(0.6325, abs=1e-4)
    assert long.duration == pytest.approx(1.8221, abs=1e-4)
    assert np.allclose(short.sample(0.0)[2], [2.0, 2.0])  # t = 0 already accelerates
    assert np.allclose(short.sample(0.1)[2], [2.0, 2.0])
    assert np.allclose(short.sample(0.5)[2], [-2.0, -2.0])


def test_non_straight_accelerations_are_refused():
    with pytest.raises(UserInputError, match="proportional"):
        BangBangLine.from_acceleration([0, 0], [0.2, 0.1], [2.0, 2.0])


def test_positions_are_the_samples_positions():
    """``positions(times)`` (mpc's reference at its knots) gives the bits of
    ``sample(t)[0]`` at every time, before the start, inside, at and after the end."""
    from torquemin.core.trajectories import ConstantOrientationLine

    times = np.array([-0.1, 0.0, 1e-9, 0.13, 0.5, 0.77, 1.0 - 1e-12, 1.0, 1.4])
    lines = [BangBangLine(np.array([1.0, -0.5]), np.array([0.3, 0.2]), 1.0),
             QuinticLine(np.array([0.2, 0.1, 0.4]), np.array([-0.1, 0.3, 0.05]), 1.0)]
    rotation = np.linalg.qr(np.arange(1.0, 10.0).reshape(3, 3) + np.eye(3))[0]
    lines.append(ConstantOrientationLine(position=lines[1], rotation=rotation))
    for line in lines:
        got = line.positions(times)
        assert got.shape == (times.size, line.sample(0.0)[0].size)
        for k, t in enumerate(times):
            assert np.array_equal(got[k], line.sample(t)[0]), (type(line).__name__, t)


def test_desired_positions_are_the_samples_bit_for_bit():
    """simulate takes the whole reference from desired_positions before its loop: the
    same numbers as sample(t)[0] at every step time, for the shipped lines, a pose line,
    and (time by time) a user's line whose sample is its own."""
    from torquemin.core.trajectories import ConstantOrientationLine, desired_positions

    class Shifted(QuinticLine):
        def sample(self, t):
            x, xd, xdd = super().sample(t)
            return x + 1.0, xd, xdd

    class Turned(ConstantOrientationLine):
        def sample(self, t):
            x, xd, xdd = super().sample(t)
            return -x, xd, xdd

    bang = BangBangLine.from_acceleration([1.0, -0.5], [0.3, -0.2], [1.5, 1.0])
    quintic3 = QuinticLine([0.3, 0.0, 0.5], [0.1, 0.1, 0.0], 0.7)
    lines = [bang, QuinticLine([1.0, -0.5], [0.3, -0.2], 0.8),
             ConstantOrientationLine(quintic3, np.eye(3)),
             Shifted([1.0, -0.5], [0.3, -0.2], 0.8),
             Turned(quintic3, np.eye(3)),  # a pose line's own sample
             ConstantOrientationLine(Shifted([0.3, 0.0, 0.5], [0.1, 0.1, 0.0], 0.7),
                                     np.eye(3))]  # a plain pose line around a user's line
    dt = 0.001
    for traj in lines:
        times = np.arange(int(traj.duration / dt) + 300) * dt  # past the end too
        expected = np.array([traj.sample(k * dt)[0] for k in range(times.size)])
        assert np.array_equal(desired_positions(traj, times), expected), type(traj)
