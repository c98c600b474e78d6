# SPDX-License-Identifier: GPL-3.0-or-later
"""A dance's 79-d poses as VMD bone tracks: reduced (sparse bezier keys) or keyed every frame.

:func:`reduce_pose` runs :func:`.keyreduce.reduce_tracks` on the pose's
tracks (センター's position, the 19 rotations) with the dance's beats and
half-beats as preferred key frames; :func:`reduced_bone_tracks` turns the result
into :class:`.vmd.BoneTrack` objects (key values the reduction's: rotations
moved off a bending path within the tolerance, the centre's the dense positions;
curves the fitted bytes), :func:`every_frame_bone_tracks` keys every
frame with linear curves.  :func:`playback_pose` is what MMD plays from such
tracks, sampled back into poses (the test of every reduction).

Arrays: T frames; pose (T, 79) as :mod:`.skeleton` defines it.
"""
from __future__ import annotations

import numpy as np

from .keyreduce import ReducedKeys, Tolerance, TrackSamples, preferred_frames, reduce_tracks
from .skeleton import POSE_BONES, POSE_DIM, POSE_POSITION_BONE, POSE_ROTATION_BONES, pose_rotation_slice

__all__ = ["pose_tracks", "reduce_pose", "reduced_bone_tracks", "every_frame_bone_tracks", "playback_pose"]


def _check_pose(pose) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != POSE_DIM or pose.shape[0] < 1:
        raise ValueError(f"pose must be (T, {POSE_DIM}) with T >= 1, got {pose.shape}")
    return pose


def pose_tracks(pose) -> list[TrackSamples]:
    """The 20 tracks of a pose sequence ``(T, 79)``: センター's location, then the 19 rotations."""
    pose = _check_pose(pose)
    tracks = [TrackSamples(POSE_POSITION_BONE, locations=pose[:, :3])]
    for k, name in enumerate(POSE_ROTATION_BONES):
        tracks.append(TrackSamples(name, rotations=pose[:, pose_rotation_slice(k)]))
    return tracks


def reduce_pose(pose, *, fps: float = 30.0, grid=None, time_offset: float = 0.0,
                tolerance: Tolerance | None = None) -> ReducedKeys:
    """Sparse keys for a pose sequence ``(T, 79)`` sampled at ``fps`` (pose i at time
    ``time_offset + i / fps`` on ``grid``'s axis, whose beats and half-beats keys prefer)."""
    pose = _check_pose(pose)
    preferred = None if grid is None else preferred_frames(grid, pose.shape[0], fps, time_offset=time_offset)
    return reduce_tracks(pose_tracks(pose), fps=fps, preferred=preferred, tolerance=tolerance)


def reduced_bone_tracks(reduced: ReducedKeys, pose, *, frame_offset: int = 0) -> list:
    """:class:`.vmd.BoneTrack` per reduced track: keys at ``frame_offset + key index``, the key
    values the reduction chose (rotations; locations from ``pose (T, 79)`` at the key frames), the
    fitted curves."""
    from .vmd import BoneTrack

    pose = _check_pose(pose)
    out = []
    values = reduced.rotations or [None] * len(reduced.names)
    for name, frames, curves, rotations in zip(reduced.names, reduced.frames, reduced.curves, values):
        if name == POSE_POSITION_BONE:
            track = BoneTrack.linear(name, frames + frame_offset, locations=pose[frames, :3])
        else:
            k = POSE_ROTATION_BONES.index(name)
            if rotations is None:
                rotations = pose[frames][:, pose_rotation_slice(k)]
            track = BoneTrack.linear(name, frames + frame_offset, rotations=rotations)
        track.interpolation = np.asarray(curves, dtype=np.uint8).copy()
        out.append(track)
    return out


def every_frame_bone_tracks(pose, *, frame_offset: int = 0) -> list:
    """:class:`.vmd.BoneTrack` per pose bone keyed on every frame, linear curves."""
    from .vmd import BoneTrack

    pose = _check_pose(pose)
    frames = np.arange(pose.shape[0], dtype=np.int64) + frame_offset
    tracks = [BoneTrack.linear(POSE_POSITION_BONE, frames, locations=pose[:, :3])]
    for k, name in enumerate(POSE_ROTATION_BONES):
        tracks.append(BoneTrack.linear(name, frames, rotations=pose[:, pose_rotation_slice(k)]))
    return tracks


def playback_pose(tracks, frames) -> np.ndarray:
    """The poses ``(T, 79)`` MMD plays from ``tracks`` (a mapping or list of BoneTrack; pose bones
    not among them rest) at VMD ``frames (T,)``: センター's location and the 19 rotations as keyed
    (FK: this is the bake of such a motion with IK off)."""
    from .curves import sample_tracks

    by_name = tracks if isinstance(tracks, dict) else {t.name: t for t in tracks}
    loc, rot = sample_tracks([by_name.get(n) for n in POSE_BONES], frames)
    pose = np.empty((loc.shape[0], POSE_DIM))
    pose[:, :3] = loc[:, 0]
    pose[:, 3:] = rot[:, 1:].reshape(loc.shape[0], -1)
    return pose
