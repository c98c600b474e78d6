# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD bezier fitting: known curves are found, byte grids kept, and Blender's component-wise
playback of a slerp segment stays within what the key reduction assumes."""
import numpy as np
import pytest

from machinedancing.core.motion import curves, keyfit, keysegments


def _samples(controls, lengths):
    """Samples at every frame inside segments of ``lengths`` eased by ``controls (S, 4)`` bytes."""
    seg, u = keyfit.segment_samples(np.asarray(lengths), steps=1)
    target = curves.bezier_ease(u, np.asarray(controls)[seg])
    return seg, u, target


def test_fit_ease_finds_known_mmd_curves_on_the_byte_grid():
    rng = np.random.default_rng(2)
    x = np.sort(rng.integers(5, 123, size=(40, 2)), axis=1)
    known = np.stack([x[:, 0], rng.integers(0, 128, 40), x[:, 1], rng.integers(0, 128, 40)], axis=-1)
    lengths = rng.integers(8, 30, size=40)
    seg, u, target = _samples(known, lengths)
    start = keyfit.chord_start(seg, u, target, 40)
    controls, E = keyfit.fit_ease(seg, u, target, np.ones_like(u), 40, start=start,
                                  near=np.full(40, np.inf))
    assert np.all(np.abs(controls * 127.0 - np.round(controls * 127.0)) < 1e-9)    # bytes
    np.testing.assert_allclose(E, curves.bezier_ease(u, np.round(controls * 127.0)[seg]), atol=1e-9)
    worst = np.maximum.reduceat(np.abs(E - target), np.searchsorted(seg, np.arange(40)))
    assert np.median(worst) < 1e-3 and np.mean(worst < 5e-3) > 0.9


def test_y_only_fit_is_exact_on_a_straight_x():
    seg, u, target = _samples(np.array([[42, 10, 85, 120]]), [20])
    controls, E = keyfit.fit_y_only(seg, u, target, np.ones_like(u), 1)
    np.testing.assert_array_equal(np.round(controls * 127.0), [[42, 10, 85, 120]])
    np.testing.assert_allclose(E, target, atol=1e-12)


def test_segment_parameters_solve_each_distinct_curve_once_and_agree_with_a_direct_solve():
    x1 = np.array([20, 20, 64, 20, 0]) / 127.0
    x2 = np.array([107, 107, 64, 107, 127]) / 127.0
    lengths = np.array([5, 5, 9, 7, 3])
    seg, u, s = keyfit.segment_parameters(lengths, x1, x2, steps=2)
    seg2, u2 = keyfit.segment_samples(lengths, steps=2)
    np.testing.assert_array_equal(seg, seg2)
    np.testing.assert_array_equal(u, u2)
    np.testing.assert_allclose(s, curves.bezier_parameter(u, x1[seg], x2[seg]), atol=1e-12)


def test_nlerp_parameter_inverts_slerp_parameter():
    e = np.linspace(0.0, 1.0, 11)
    for theta in (1e-8, 0.1, 0.7, 1.5):
        t = keyfit.nlerp_parameter(e, np.full_like(e, theta))
        np.testing.assert_allclose(keyfit.slerp_parameter(t, np.full_like(e, theta)), e, atol=1e-12)


@pytest.mark.parametrize("turn_deg", [5.0, keysegments.BLENDER_SAFE_TURN_DEG])
def test_small_turns_need_no_blender_check(turn_deg):
    """Below BLENDER_SAFE_TURN_DEG, Blender's refitted component-wise curves follow MMD's slerp
    within 0.002° whatever the curve (the key reduction skips the check there)."""
    rng = np.random.default_rng(7)
    controls = rng.integers(0, 128, size=(500, 4)) / 127.0
    lengths = rng.integers(1, 40, size=500)
    theta = np.full(500, np.radians(turn_deg) / 2.0)           # quaternion-space angle
    _, worst = keyfit.nlerp_y_controls(lengths, theta, controls)
    assert np.degrees(worst).max() <= 0.002


def test_long_turns_are_refitted_for_blender():
    controls = np.array([[64, 0, 64, 127]]) / 127.0
    theta = np.array([np.radians(80.0) / 2.0])
    y, worst = keyfit.nlerp_y_controls(np.array([20]), theta, controls)
    # the refit moves the y handles, and leaves an error far below the uncorrected one
    seg, u = keyfit.segment_samples(np.array([20]))
    s = curves.bezier_parameter(u, controls[0, 0], controls[0, 2])
    e = keyfit.bezier_y(s, controls[0, 1], controls[0, 3])
    raw = 2 * theta[0] * np.abs(keyfit.slerp_parameter(e, theta[0]) - e).max()
    assert worst[0] < 0.5 * raw and not np.allclose(y[0], controls[0, [1, 3]])
