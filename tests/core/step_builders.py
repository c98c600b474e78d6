# SPDX-License-Identifier: GPL-3.0-or-later
"""A synthetic step sequence on the standard skeleton (foot planting and IK-legged VMD tests)."""
from __future__ import annotations

import numpy as np

from machinedancing.core.motion import foot_planting
from machinedancing.core.motion.skeleton import STANDARD

REST_ANKLE_L = STANDARD.rest_heads[STANDARD.index("左足首")]
REST_ANKLE_R = STANDARD.rest_heads[STANDARD.index("右足首")]
FOOT = STANDARD.rest_heads[STANDARD.index("左つま先")] - REST_ANKLE_L


def rest_pose(T: int) -> np.ndarray:
    """(T, 79) the rest pose with the centre 0.6 u lower (knees a little bent, as a dancer stands)."""
    pose = np.zeros((T, 79))
    pose[:, 3 + 3::4] = 1.0                           # every quaternion's w
    pose[:, 1] = -0.6
    return pose


def legs_on(pose, left_ankle, right_ankle) -> np.ndarray:
    """``pose (T, 79)`` with its legs solved onto the ankle paths ``(T, 3)`` each, the feet flat."""
    ankles = np.stack([left_ankle, right_ankle], axis=1)
    toes = ankles + np.array([FOOT, FOOT * [-1, 1, 1]])[None]
    return foot_planting.solve_legs(pose, ankles, toes)[0]


def step_sequence() -> tuple[np.ndarray, np.ndarray]:
    """(pose (100, 79), swing (100,) bool): the left foot stands sliding slowly (0.45 u/s), lifts and
    steps 3 u forward over 15 frames, then stands again sliding on; the right foot stands still."""
    T = 100
    t = np.arange(T)
    left = np.tile(REST_ANKLE_L, (T, 1))
    left[:, 0] += 0.015 * t                                       # the raw foot slides all along
    swing = (t >= 40) & (t < 55)
    u = np.clip((t - 40) / 15.0, 0.0, 1.0)
    left[:, 2] -= 3.0 * (3 * u ** 2 - 2 * u ** 3)
    left[swing, 1] += 1.5 * np.sin(np.pi * u[swing])
    right = np.tile(REST_ANKLE_R, (T, 1))
    return legs_on(rest_pose(T), left, right), swing


def glide_sequence(distance: float = 4.0, frames: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(pose (100, 79), glide (100,) bool): the body stands (its centre 1.5 u low, the knees bent),
    then glides ``distance`` u forward over ``frames`` frames from frame 40 with both feet flat on the
    floor (too fast to stand: no contact), then stands again."""
    T = 100
    t = np.arange(T)
    pose = rest_pose(T)
    pose[:, 1] = -1.5
    u = np.clip((t - 40) / frames, 0.0, 1.0)
    move = -distance * (3 * u ** 2 - 2 * u ** 3)
    pose[:, 2] += move
    left, right = np.tile(REST_ANKLE_L, (T, 1)), np.tile(REST_ANKLE_R, (T, 1))
    left[:, 2] += move
    right[:, 2] += move
    return legs_on(pose, left, right), (t > 40) & (t < 40 + frames)


def bounce_sequence(dip: float = 1.0, sway: float = 0.5, frames: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(pose (100, 79), bounce (100,) bool): the body stands, then from frame 40 for ``frames`` frames
    both feet glide 8 u forward on the floor (too fast to stand) while the centre bends down ``dip`` u
    at the knees and comes back up and sways ``sway`` u to the side and back (it accelerates as if a
    foot pushed it, with none standing: a generated dance's bounce), then stands again."""
    T = 100
    t = np.arange(T)
    pose = rest_pose(T)
    u = np.clip((t - 40) / frames, 0.0, 1.0)
    bump = np.sin(np.pi * u) ** 2
    pose[:, 1] -= dip * bump
    pose[:, 0] += sway * bump
    move = -8.0 * (3 * u ** 2 - 2 * u ** 3)
    pose[:, 2] += move
    left, right = np.tile(REST_ANKLE_L, (T, 1)), np.tile(REST_ANKLE_R, (T, 1))
    left[:, 2] += move
    right[:, 2] += move
    return legs_on(pose, left, right), (t > 40) & (t < 40 + frames)
