# SPDX-License-Identifier: GPL-3.0-or-later
"""A dance's 79-d poses as VMD bone tracks: reduced (sparse bezier keys) or keyed every frame.

:func:`reduce_pose` runs :func:`.keyreduce.reduce_tracks` on the pose's
tracks (センター's position, the 19 rotations) with the dance's beats and
half-beats as preferred key frames; :func:`reduced_bone_tracks` turns the result
into :class:`.vmd.BoneTrack` objects (key values the reduction's: rotations
moved off a bending path within the tolerance, locations the dense positions;
curves the fitted bytes), :func:`every_frame_bone_tracks` keys every
frame with linear curves.  :func:`playback_pose` is what MMD plays from such
tracks with the legs' IK off, sampled back into poses (the test of every FK reduction).

IK legs: :func:`reduce_ik_legs` (or :func:`every_frame_ik_tracks`) keys the four IK bones
(:func:`ik_bone_locations`: 足ＩＫ where the pose's ankle is, つま先ＩＫ, its child, where the toe
is; no IK bone turns), as a hand-made dance keys its legs, a standing foot's IK bone one held
segment keyed where the foot lands and where it lifts (:func:`reduce_held`).  Played with the
legs' IK on, MMD solves the legs onto them from the keyed leg rotations, so a pose whose legs were
solved onto these points from those rotations (:mod:`.foot_planting`) plays back as it is.

Arrays: T frames; pose (T, 79) as :mod:`.skeleton` defines it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..runs import true_runs
from . import quat
from .keyreduce import ReducedKeys, Tolerance, TrackSamples, preferred_frames, reduce_tracks
from .keysegments import LINEAR_CURVE_BYTES
from .skeleton import POSE_BONES, POSE_DIM, POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

__all__ = ["LEG_IK_BONES", "IK_POSITION_TOLERANCE", "ik_bone_locations", "ik_locations_from_goals",
           "ik_goals_from_locations", "HeldSeries", "held_series", "reduce_held", "reduce_ik_legs",
           "pose_tracks", "reduce_pose", "reduced_bone_tracks", "every_frame_bone_tracks", "every_frame_ik_tracks",
           "playback_pose"]

#: Largest distance (MMD units, 0.1 ≈ 8 mm) between the reduced and the dense path of a leg IK bone
#: (a foot in the air; a standing one holds exactly).  On chaos_god 0.02 (the centre's) keys 足ＩＫ
#: 7.9 times a second, 0.05 6.3 times and 0.1 5.4 times; the hand-made dances key it 3.1-8.0 times
#: (mean 5.4).
IK_POSITION_TOLERANCE = 0.1
#: A held run's values may stray this far (MMD units) from its first and still be keyed as held
#: (the leg IK solver meets its goal within 1e-5).
HOLD_SPREAD = 1e-3
#: How far (MMD units) :func:`reduce_held` lifts the series after each held run.
_HOLD_LIFT = 1000.0
#: The IK bones an IK-legged dance keys: (IK bone, the joint it stands on, its parent IK bone or None).
LEG_IK_BONES = (("左足ＩＫ", "左足首", None), ("右足ＩＫ", "右足首", None),
                ("左つま先ＩＫ", "左つま先", "左足ＩＫ"), ("右つま先ＩＫ", "右つま先", "右足ＩＫ"))


def _check_pose(pose) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != POSE_DIM or pose.shape[0] < 1:
        raise ValueError(f"pose must be (T, {POSE_DIM}) with T >= 1, got {pose.shape}")
    return pose


def ik_bone_locations(pose) -> dict:
    """{IK bone: (T, 3) its VMD location} putting each of :data:`LEG_IK_BONES` on the joint it stands
    on in the FK of ``pose (T, 79)`` (:func:`ik_locations_from_goals`)."""
    pose = _check_pose(pose)
    joints = STANDARD.joints_from_pose(pose)
    return ik_locations_from_goals({name: joints[:, STANDARD.index(joint)] for name, joint, _ in LEG_IK_BONES})


def ik_locations_from_goals(goals, rotations=None) -> dict:
    """{IK bone: (T, 3) VMD location} of the leg IK bones whose heads are at ``goals`` ({IK bone of
    :data:`LEG_IK_BONES`: (T, 3) world position}): a bone's location is its move from its rest head,
    つま先ＩＫ's in its parent 足ＩＫ's frame (MMD's rule for a child: ``goal = goal_parent + Q_parent
    (rest offset + location)``), ``rotations`` ({IK bone: (T, 4)}, x, y, z, w) the 足ＩＫ's turns
    (none: unturned)."""
    rotations = rotations or {}
    heads = {name: STANDARD.rest_heads[STANDARD.index(name)] for name, _, _ in LEG_IK_BONES}
    out = {}
    for name, _, parent in LEG_IK_BONES:
        goal = np.asarray(goals[name], dtype=float)
        if parent is None:
            out[name] = goal - heads[name]
            continue
        rel = goal - np.asarray(goals[parent], dtype=float)
        if parent in rotations:
            rel = quat.rotate(quat.conjugate(rotations[parent]), rel)
        out[name] = rel - (heads[name] - heads[parent])
    return out


def ik_goals_from_locations(locations, rotations=None) -> dict:
    """{IK bone: (T, 3) world head} of leg IK bones keyed ``locations`` (and ``rotations``, see
    :func:`ik_locations_from_goals`, its inverse)."""
    rotations = rotations or {}
    out = {}
    for name, _, parent in LEG_IK_BONES:        # (parents come first)
        head = STANDARD.rest_heads[STANDARD.index(name)]
        loc = np.asarray(locations[name], dtype=float)
        if parent is None:
            out[name] = head + loc
            continue
        rel = head - STANDARD.rest_heads[STANDARD.index(parent)] + loc
        if parent in rotations:
            rel = quat.rotate(rotations[parent], rel)
        out[name] = out[parent] + rel
    return out


def reduce_held(track: TrackSamples, held, *, fps: float, preferred=None, tolerance: Tolerance | None = None
                ) -> ReducedKeys:
    """:func:`.keyreduce.reduce_tracks` of one location track ``(T, 3)`` that holds still on runs of
    ``held (T,)`` (a standing foot's IK bone): each run of three frames or more of it that does not
    move (steps under a tenth of :data:`HOLD_SPREAD`, all within it of the run's first value) is one segment, keyed on its first and last frame at
    that value, and no other segment reaches into it (runs that move are reduced as any motion).

    The runs' inner frames are taken out and everything after each run is lifted by
    :data:`_HOLD_LIFT` units, so that a run is one step of the series which no longer segment can
    cross within the tolerance (the reduction keys both its ends: a one-step segment always plays
    exactly); the keys are then put back on the dance's own frames.  A segment off the runs plays
    the same frames on either time axis, and lifting both ends of a segment lifts its whole curve, so
    the tolerance holds on the dance; a run plays its value throughout (linear between equal keys).
    """
    series = held_series(track.locations, held)
    if series is None:
        return reduce_tracks([TrackSamples(track.name, locations=np.asarray(track.locations, dtype=float))], fps=fps,
                             preferred=preferred, tolerance=tolerance)
    pref = None if preferred is None else np.asarray(preferred, dtype=bool)[series.index]
    reduced = reduce_tracks([TrackSamples(track.name, locations=series.lifted)], fps=fps, preferred=pref,
                            tolerance=tolerance)
    reduced.frames, reduced.curves = [series.frames_of(reduced.frames[0])], [series.curves_of(reduced.frames[0],
                                                                                               reduced.curves[0])]
    reduced.n_frames = series.values.shape[0]
    reduced.held_values = series.values                            # the values keyed (runs made exact)
    return reduced


@dataclass
class HeldSeries:
    """A location track made ready for :func:`reduce_held`'s reduction: ``index (S,)`` the frames kept
    (a held run's inner frames taken out), ``lifted (S, 3)`` their values with everything after each run
    lifted by :data:`_HOLD_LIFT`, ``values (T, 3)`` the track with its runs made exact, ``run_ends`` the
    runs' last frames."""

    index: np.ndarray
    lifted: np.ndarray
    values: np.ndarray
    run_ends: np.ndarray

    def frames_of(self, keys: np.ndarray) -> np.ndarray:
        """The dance frames of key indices into :attr:`lifted`."""
        return self.index[np.asarray(keys)]

    def curves_of(self, keys: np.ndarray, curves: np.ndarray) -> np.ndarray:
        """The keys' curves, a held run's (the key on its last frame) linear and constant."""
        curves = np.array(curves, dtype=np.uint8)
        curves[np.isin(self.frames_of(keys), self.run_ends)] = LINEAR_CURVE_BYTES
        return curves


def held_series(locations, held) -> HeldSeries | None:
    """The :class:`HeldSeries` of ``locations (T, 3)`` held on runs of ``held (T,)`` (:func:`reduce_held`),
    or None when no run holds still."""
    loc = np.array(locations, dtype=float)
    T = loc.shape[0]
    held = np.asarray(held, dtype=bool)
    # the held steps that do not move (a foot standing on its toe while the heel lifts moves its ankle)
    still = held[:-1] & held[1:] & np.all(np.abs(np.diff(loc, axis=0)) <= HOLD_SPREAD / 10.0, axis=1)
    starts, stops = true_runs(still)                # still steps a .. b - 1: frames a .. b
    runs = [(a, b) for a, b in zip(starts.tolist(), stops.tolist())
            if b - a >= 2 and np.max(np.abs(loc[a:b + 1] - loc[a])) <= HOLD_SPREAD]
    if not runs:
        return None
    kept = np.ones(T, dtype=bool)
    lift = np.zeros(T)
    for a, b in runs:
        loc[a:b + 1] = loc[a]
        kept[a + 1:b] = False
        lift[b:] += _HOLD_LIFT
    index = np.flatnonzero(kept)                                   # compressed sample -> frame
    return HeldSeries(index=index, lifted=loc[index] + lift[index, None], values=loc,
                      run_ends=np.array([b for _, b in runs], dtype=np.int64))


def reduce_ik_legs(pose, contacts, *, fps: float = 30.0, preferred=None, tolerance: Tolerance | None = None
                   ) -> list:
    """:class:`.vmd.BoneTrack` of the 4 leg IK bones of ``pose (T, 79)`` (:func:`ik_bone_locations`),
    reduced within ``tolerance`` (default :data:`IK_POSITION_TOLERANCE`) by :func:`reduce_held`, a
    foot's IK bones held where ``contacts (T, 4)`` (:data:`.foot_contact.SOLE_POINTS` order: left
    ankle, left toe, right ankle, right toe) say a point of that foot stands and the bone does not move."""
    from .vmd import BoneTrack

    tolerance = tolerance or Tolerance(position=IK_POSITION_TOLERANCE)
    contacts = np.asarray(contacts, dtype=bool)
    out = []
    for name, loc in ik_bone_locations(pose).items():
        side = 0 if name.startswith("左") else 1
        held = contacts[:, 2 * side] | contacts[:, 2 * side + 1]
        reduced = reduce_held(TrackSamples(name, locations=loc), held, fps=fps, preferred=preferred,
                              tolerance=tolerance)
        frames = reduced.frames[0]
        values = getattr(reduced, "held_values", loc)
        track = BoneTrack.linear(name, frames, locations=values[frames])
        track.interpolation = np.asarray(reduced.curves[0], dtype=np.uint8).copy()
        out.append(track)
    return out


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
    values the reduction chose (rotations; the centre's locations from ``pose (T, 79)`` at the key
    frames), the fitted curves."""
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


def every_frame_ik_tracks(pose, *, frame_offset: int = 0) -> list:
    """:class:`.vmd.BoneTrack` of the 4 leg IK bones of ``pose (T, 79)`` keyed on every frame."""
    from .vmd import BoneTrack

    frames = np.arange(np.asarray(pose).shape[0], dtype=np.int64) + frame_offset
    return [BoneTrack.linear(name, frames, locations=loc) for name, loc in ik_bone_locations(pose).items()]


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
