# SPDX-License-Identifier: GPL-3.0-or-later
"""What a directing operation (``directing``) did to a dance's VMD, measured as issue 22 states it.

* :func:`keys_outside` — every bone key outside frames ``[first, last]``, as raw records (frame,
  name, location, rotation and curve bytes): an operation keeps them all (compare two with ``==``).
* :func:`bar_change` — per bar, the mean distance (MMD units) of the body joints of two VMDs as MMD
  plays them (leg IK solved, ``motion.bake``) at 32 samples per bar, each bar centred horizontally
  (``structure_measures.bar_distances``' dance distance of a bar to itself in the other dance).
* :func:`splice_jerk` — the jerk (``metrics.jerk``) of the joints over the fades of a splice
  (``directing.LEFT_FADE`` before bar a, ``directing.RIGHT_FADE`` after bar b) against the jerk over
  the bars a .. b inside it: joins as smooth as the dance inside are a ratio near 1.
"""
from __future__ import annotations

import numpy as np

from . import metrics
from .structure_measures import DanceJoints, bar_windows

__all__ = ["keys_outside", "baked_joints", "bar_change", "splice_jerk"]


def keys_outside(motion, first: int, last: int) -> dict:
    """{(bone name, frame): the record's bytes} of every bone key with a frame outside ``[first, last]``."""
    names = motion.bone_names()
    frames = np.asarray(motion.bones["frame"], dtype=np.int64)
    out = {}
    for i in np.flatnonzero((frames < first) | (frames > last)):
        out[(names[i], int(frames[i]))] = motion.bones[i].tobytes()
    return out


def baked_joints(motion, n_frames: int) -> DanceJoints:
    """The body joints of a VMD as MMD plays it (``motion.bake``, IK solved) at frames 0 .. n − 1."""
    from ..motion.bake import bake_motion

    frames = np.arange(n_frames, dtype=float)
    baked = bake_motion(motion, frames=frames)
    body = metrics.body_joint_indices()
    return DanceJoints(frames / 30.0, np.asarray(baked.joints)[:, body])


def bar_change(a: DanceJoints, b: DanceJoints, grid, bars) -> np.ndarray:
    """(N,) per grid bar of ``bars (N,)``: the mean joint distance between dances ``a`` and ``b`` (MMD units)."""
    wa, wb = bar_windows(a, grid, bars), bar_windows(b, grid, bars)
    return np.linalg.norm(wa - wb, axis=-1).mean(axis=(1, 2))


def splice_jerk(dance: DanceJoints, grid, a: int, b: int, *, left=(-0.8, -0.5), right=(1.0, 1.5)) -> tuple[float, float]:
    """(mean jerk over the two fades of a splice of grid bars a .. b, mean jerk over bars a .. b), units / s³."""
    fps = 1.0 / float(np.median(np.diff(dance.times)))
    jerk = metrics.jerk(dance.joints, fps)
    mid = dance.times[:jerk.size] + 1.5 / fps                 # sample i spans frames i .. i + 3
    p = np.asarray(grid.time_to_position(mid), dtype=float)
    joins = ((p >= a + left[0]) & (p < a + left[1])) | ((p >= b + right[0]) & (p < b + right[1]))
    inside = (p >= a) & (p < b + 1) & ~joins
    return float(jerk[joins].mean()), float(jerk[inside].mean())
