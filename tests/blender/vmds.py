# SPDX-License-Identifier: GPL-3.0-or-later
"""A test dance built with core.motion.vmd: bezier curves, folded bones (グルーブ, 腰, twist) and leg IK."""
from __future__ import annotations

import numpy as np

from machinedancing.core.motion import quat
from machinedancing.core.motion.vmd import BoneTrack, VmdMotion


def _track(name, frames, rng, *, loc_scale=0.0, rot_scale=0.0, loc_base=(0.0, 0.0, 0.0), axis=None):
    frames = np.asarray(frames)
    k = len(frames)
    loc = np.asarray(loc_base) + loc_scale * rng.normal(size=(k, 3))
    if rot_scale:
        ax = rng.normal(size=(k, 3)) if axis is None else np.broadcast_to(axis, (k, 3))
        rot = quat.from_axis_angle(ax, rot_scale * rng.uniform(-1, 1, size=k))
    else:
        rot = None
    t = BoneTrack.linear(name, frames, loc, rot)
    # MMD-style eases: random control points on every channel, some keys left linear
    curves = rng.integers(0, 128, size=(k, 4, 4)).astype(np.uint8)
    curves[::3] = (20, 20, 107, 107)
    t.interpolation = curves
    return t


def dance_motion(seed: int = 0, length: int = 120) -> VmdMotion:
    """A short dance exercising what the bake folds and solves (frames 0..length)."""
    rng = np.random.default_rng(seed)

    def keys(step):
        f = np.unique(np.concatenate([[0], np.arange(0, length, step) + rng.integers(0, 3, size=len(
            np.arange(0, length, step))), [length]]))
        return f[f <= length]

    tracks = [
        _track("センター", keys(9), rng, loc_scale=0.8),
        _track("グルーブ", keys(17), rng, loc_scale=0.3),
        _track("上半身", keys(8), rng, rot_scale=0.35),
        _track("上半身2", keys(12), rng, rot_scale=0.25),
        _track("首", keys(15), rng, rot_scale=0.2),
        _track("頭", keys(10), rng, rot_scale=0.3),
        _track("下半身", keys(11), rng, rot_scale=0.25),
        _track("腰", keys(20), rng, rot_scale=0.15),
        _track("左足ＩＫ", keys(10), rng, loc_scale=0.7, rot_scale=0.2),
        _track("右足ＩＫ", keys(13), rng, loc_scale=0.7, rot_scale=0.2),
        _track("左つま先ＩＫ", keys(19), rng, loc_scale=0.3),
    ]
    for side in "左右":
        tracks += [
            _track(side + "肩", keys(14), rng, rot_scale=0.2),
            _track(side + "腕", keys(7), rng, rot_scale=0.8),
            _track(side + "腕捩", keys(16), rng, rot_scale=0.5, axis=(1.0, -0.6, 0.0)),
            _track(side + "ひじ", keys(9), rng, rot_scale=0.9),
            _track(side + "手捩", keys(12), rng, rot_scale=0.5, axis=(1.0, -0.8, 0.0)),
            _track(side + "手首", keys(10), rng, rot_scale=0.5),
        ]
    return VmdMotion.from_bone_tracks(tracks, model_name="test", ik_enabled={"左足ＩＫ": True, "右足ＩＫ": True})


def write_test_vmd(path, seed: int = 0, length: int = 120) -> None:
    from machinedancing.core.motion.vmd_file import write_vmd

    write_vmd(dance_motion(seed, length), path)
