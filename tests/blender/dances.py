# SPDX-License-Identifier: GPL-3.0-or-later
"""Smooth synthetic 79-d pose sequences (core conventions) for keyframe and retarget tests."""
from __future__ import annotations

import numpy as np

from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES


def synthetic_pose(T: int = 90, seed: int = 0, amplitude: float = 0.6) -> np.ndarray:
    """(T, 79): centre sways (MMD units), every bone turns about its own random axis sinusoidally."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    pose = np.zeros((T, 79))
    for c in range(3):
        pose[:, c] = rng.uniform(0.3, 1.5) * np.sin(2 * np.pi * rng.uniform(0.3, 1.2) * t + rng.uniform(0, 6))
    for k in range(len(POSE_ROTATION_BONES)):
        axis = rng.normal(size=3)
        ang = amplitude * np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * t + rng.uniform(0, 6)) + rng.uniform(-0.3, 0.3)
        pose[:, 3 + 4 * k:7 + 4 * k] = quat.from_axis_angle(np.broadcast_to(axis, (T, 3)), ang)
    return pose
