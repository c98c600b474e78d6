# SPDX-License-Identifier: GPL-3.0-or-later
"""The centre while no foot stands: constant horizontal velocity, never pushed up, never lower."""
import numpy as np
import pytest

from machinedancing.core.motion import centre_flight


def test_the_concave_majorant_is_the_lowest_concave_path_above():
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = rng.normal(size=rng.integers(2, 30)).cumsum()
        m = centre_flight.concave_majorant(y)
        assert np.all(m >= y - 1e-12)
        assert np.all(np.diff(m, 2) <= 1e-12)                        # concave
        assert m[0] == y[0] and m[-1] == y[-1]
        # lowest: on every stretch between two points it touches, it is the line between them
        touch = np.flatnonzero(np.abs(m - y) < 1e-12)
        for a, b in zip(touch[:-1], touch[1:]):
            np.testing.assert_allclose(m[a:b + 1], np.linspace(y[a], y[b], b - a + 1), atol=1e-12)
    concave = -np.arange(10.0) ** 2
    np.testing.assert_array_equal(centre_flight.concave_majorant(concave), concave)   # already concave: as it is
    dip = np.r_[0.0, -1.0, -2.0, -1.0, 0.0]
    np.testing.assert_array_equal(centre_flight.concave_majorant(dip), np.zeros(5))   # a dip: the chord


def test_a_free_run_flies_and_standing_frames_do_not_move():
    T = 60
    t = np.arange(T)
    centre = np.c_[np.sin(t / 4.0), -0.5 * np.sin(np.pi * np.clip((t - 20) / 15, 0, 1)), 0.1 * t ** 1.5]
    free = (t >= 20) & (t < 35)
    free[:5] = True                                                  # a run at the start: no frame before it
    d = centre_flight.flight_offsets(centre, free)
    flown = centre + d
    np.testing.assert_array_equal(d[~free], 0.0)                     # standing frames (19 and 35 too)
    np.testing.assert_array_equal(d[:5], 0.0)                        # the run touching the start is left
    run = flown[19:36]                                               # the run and its two standing frames
    np.testing.assert_allclose(np.diff(run[:, [0, 2]], 2, axis=0), 0.0, atol=1e-12)   # constant velocity
    assert np.all(np.diff(run[:, 1], 2) <= 1e-12)                    # never accelerates upward
    assert np.all(d[:, 1] >= 0.0)                                    # never lower than before
    np.testing.assert_allclose(flown[20:35, 1], centre[19, 1], atol=1e-12)   # the dip is flown over level
    assert np.all(np.diff(centre[19:36, 1], 2)[6:9] > 0)              # (where the motion was pushed up)


def test_flight_offsets_check_shapes():
    with pytest.raises(ValueError):
        centre_flight.flight_offsets(np.zeros((5, 3)), np.zeros(4, dtype=bool))
    np.testing.assert_array_equal(centre_flight.flight_offsets(np.zeros((5, 3)), np.zeros(5, dtype=bool)), 0.0)
