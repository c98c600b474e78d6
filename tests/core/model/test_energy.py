# SPDX-License-Identifier: GPL-3.0-or-later
"""energy.py on hand-made signals with known answers."""
import numpy as np
import pytest

from machinedancing.core.model import energy
from machinedancing.core.motion.skeleton import POSE_DIM, STANDARD


def test_window_energy_of_a_ramp_and_a_sine():
    s = 48
    ramp = np.linspace(0.0, 4.7, s)[:, None] * np.ones((1, 3))          # steps of 0.1 in 3 dims
    assert energy.window_energy(ramp) == pytest.approx(3 * 0.1 ** 2)
    t = np.arange(s)
    sine = np.sin(2 * np.pi * t / 8.0)[:, None]                          # period 8 samples
    steps = np.diff(np.sin(2 * np.pi * t / 8.0))
    assert energy.window_energy(sine) == pytest.approx(np.mean(steps ** 2))
    assert energy.window_energy(np.stack([ramp, 2 * ramp])).tolist() == pytest.approx([0.03, 0.12])
    with pytest.raises(ValueError):
        energy.window_energy(np.zeros((1, 3)))


def test_energy_kept_of_means_of_agreeing_and_cancelling_moves():
    t = np.linspace(0, 1, 48)[:, None]
    a = np.sin(2 * np.pi * 3 * t)
    assert energy.energy_kept(a, np.stack([a, a])) == pytest.approx(1.0)
    # a move and its opposite cancel: their mean does not move at all
    assert energy.energy_kept((a - a) / 2, np.stack([a, -a])) == pytest.approx(0.0)
    # two orthogonal moves: the mean keeps half
    b = np.cos(2 * np.pi * 3 * t)
    kept = energy.energy_kept((a + b) / 2, np.stack([a, b]))
    assert kept == pytest.approx(0.5, abs=0.02)


def _pose_with_arm_angle(angles):
    """(T, 79) rest poses with 左腕 turned by ``angles (T,)`` radians about +Z."""
    from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, pose_rotation_slice
    pose = np.zeros((len(angles), POSE_DIM))
    pose[:, 6::4] = 1.0                                                    # identity quaternions (w)
    k = POSE_ROTATION_BONES.index("左腕")
    sl = pose_rotation_slice(k)
    pose[:, sl] = np.stack([np.zeros_like(angles), np.zeros_like(angles), np.sin(angles / 2), np.cos(angles / 2)], 1)
    return pose


def test_upper_body_speed_of_a_still_a_travelling_and_an_arm_swinging_figure():
    rest = _pose_with_arm_angle(np.zeros(31))
    joints = STANDARD.joints_from_pose(rest)
    assert energy.upper_body_speed(joints, 30.0) == pytest.approx(0.0, abs=1e-12)
    # the whole figure travelling does not count: speeds are relative to the centre
    moved = joints + np.linspace(0, 10, 31)[:, None, None] * np.array([1.0, 0.0, 0.0])
    assert energy.upper_body_speed(moved, 30.0) == pytest.approx(0.0, abs=1e-9)
    # the left arm turning at 1 rad/s: its elbow and wrist move at radius × 1 rad/s
    swing = STANDARD.joints_from_pose(_pose_with_arm_angle(np.arange(31) / 30.0))
    arm = STANDARD.index("左腕")
    radii = [np.linalg.norm(swing[0, STANDARD.index(n)] - swing[0, arm]) for n in ("左ひじ", "左手首")]
    expected = sum(radii) / len(energy.UPPER_BODY_JOINTS)                  # 2 of 10 joints move
    assert energy.upper_body_speed(swing, 30.0) == pytest.approx(expected, rel=1e-3)


def test_window_speed_per_bar_matches_the_per_second_speed_at_a_tempo():
    # 48 samples 1/32 bar apart of an arm turning 1 rad per bar; at 2 s per bar that is 0.5 rad/s
    angles = np.arange(48) / 32.0
    window = _pose_with_arm_angle(angles)[None]
    per_bar = energy.window_speed_per_bar(window, 1.0 / 32.0)
    joints = STANDARD.joints_from_pose(_pose_with_arm_angle(np.arange(0, 48) / 32.0))
    per_second = energy.upper_body_speed(joints, 16.0)                     # 32 samples per 2 s
    assert per_bar.shape == (1,)
    assert per_bar[0] / 2.0 == pytest.approx(per_second, rel=1e-9)
