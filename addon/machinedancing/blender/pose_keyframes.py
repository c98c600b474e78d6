# SPDX-License-Identifier: GPL-3.0-or-later
"""A 79-d pose sequence keyed onto any humanoid armature: every frame, or reduced keys.

Built on :mod:`.keyframes` (actions, bulk key writing) and, for reduced keys, on
:mod:`.mmd_fcurves` (MMD's curves as F-curve handles), so that neither of those two
imports the other.
"""
from __future__ import annotations

import numpy as np

from . import leg_ik
from .keyframes import channel_curves, ik_influence_curves, prepare_bones, write_action
from .retarget import BoneMap, Retarget, RigRest


#: Key densities of :func:`write_pose_keyframes` (the panel's "Key density").
KEY_DENSITIES = ("REDUCED", "EVERY_FRAME")


def write_pose_keyframes(armature_obj, pose: np.ndarray, *, frame_start: int = 1, density: str = "EVERY_FRAME",
                         fps: float = 30.0, grid=None, time_offset: float = 0.0, tolerance=None,
                         action_name: str = "MachineDancing", bone_map: BoneMap | None = None,
                         keep_previous: bool = True, contacts=None, keyed_tracks: dict | None = None):
    """Key a 79-d pose sequence onto an armature, in a new action.

    Args:
        armature_obj: any humanoid armature object (bones found by :func:`retarget.auto_map`
            unless ``bone_map`` is given, or the mapping stored on the object from the panel).
        pose: (T, 79) poses; pose i lands on scene frame ``frame_start + i``.
        frame_start: scene frame of pose 0.
        density: "EVERY_FRAME" (a linear key per bone per frame) or "REDUCED": sparse bezier
            keys (:func:`..core.motion.dance_keys.reduce_pose` at ``fps``, preferring the beats and
            half-beats of ``grid``, pose i being at time ``time_offset + i / fps`` on its axis),
            within ``tolerance`` (a :class:`..core.motion.keyreduce.Tolerance`; default 1° and 0.02 MMD
            units) of the poses at every frame, with free handles that play MMD's curves
            (:func:`.mmd_fcurves.track_fcurves`), so the action exports to the same VMD keys.
        action_name: the new action's name (Blender adds .001 when taken).
        bone_map: the role -> bone mapping to use.
        keep_previous: keep the previous action (fake user + muted NLA track).
        contacts: (T, 4) bool, the standing sole points of poses whose feet are planted
            (:class:`..core.motion.foot_planting.PlantedFeet`): on a rig with MMD leg IK
            (:func:`.leg_ik.find_leg_ik`) the legs are then keyed through it, as MMD dances key them:
            the IK target bones where the ankles and toes are (a standing foot one held key; within
            ``dance_keys.IK_POSITION_TOLERANCE`` in the air, reduced keys; every frame otherwise) and
            the leg IK on.  None, or a rig without leg IK: the legs are FK.
        keyed_tracks: if a dict, filled with the MMD tracks the reduced keys play ({MMD bone:
            ``vmd.BoneTrack``}, frames 0 .. T − 1 = poses 0 .. T − 1; the leg IK bones' too where the legs
            are keyed through IK): what a directed dance splices into (``directing``).

    Returns:
        The new action: quaternion keys per mapped bone (4 curves each) plus the translation
        bone's location (3 curves), an IK influence key of 0 per IK constraint of those bones (of 1
        on the leg IK where the legs are keyed through it, with the target bones' keys).
    """
    from .properties import bone_map_for

    pose = np.asarray(pose, dtype=float)
    if pose.ndim != 2 or pose.shape[0] < 1 or pose.shape[1] != 79:
        raise ValueError(f"pose must be (T, 79) with T >= 1, got {pose.shape}")
    if density not in KEY_DENSITIES:
        raise ValueError(f"density must be one of {KEY_DENSITIES}, got {density!r}")
    bone_map = bone_map or bone_map_for(armature_obj)
    bone_map.check(armature_obj.name)
    retarget = Retarget(RigRest.from_object(armature_obj), bone_map)
    legs = leg_ik.find_leg_ik(armature_obj, retarget) if contacts is not None else None
    if density == "EVERY_FRAME":
        channels = retarget.solve_pose(pose)
        curves = channel_curves(channels, frame_start + np.arange(pose.shape[0], dtype=float))
    else:
        curves, channels = _reduced_curves(retarget, pose, frame_start, fps, grid, time_offset, tolerance,
                                           keyed_tracks)
    keyed = list(channels)
    skip = set()
    if legs is not None:
        curves += _ik_leg_curves(legs, retarget, pose, contacts, frame_start, density, fps, grid, time_offset,
                                 keyed_tracks)
        curves += leg_ik.ik_state_curves(armature_obj, legs, [float(frame_start)], True)
        keyed += list(legs.targets.values())
        skip = legs.constraint_ids
    curves += ik_influence_curves(armature_obj, channels.keys(), float(frame_start), skip=skip)
    action = write_action(armature_obj, action_name, curves, keep_previous=keep_previous)
    prepare_bones(armature_obj, keyed)    # after the keys: a failed write leaves the modes alone
    return action


def _ik_leg_curves(legs, retarget, pose, contacts, frame_start, density, fps, grid, time_offset,
                   keyed_tracks=None) -> list:
    """F-curve keys of the leg IK target bones for planted poses (see write_pose_keyframes)."""
    from ..core.motion import dance_keys
    from ..core.motion.keyreduce import Tolerance, preferred_frames
    from . import mmd_fcurves

    contacts = np.asarray(contacts, dtype=bool)
    if contacts.shape != (pose.shape[0], 4):
        raise ValueError(f"contacts must be ({pose.shape[0]}, 4), got {contacts.shape}")
    if density == "EVERY_FRAME":
        tracks = dance_keys.every_frame_ik_tracks(pose)
    else:
        preferred = None if grid is None else preferred_frames(grid, pose.shape[0], fps, time_offset=time_offset)
        tolerance = Tolerance(position=dance_keys.IK_POSITION_TOLERANCE
                              - 2.0 * mmd_fcurves.LOCATION_TOLERANCE / retarget.scale)
        tracks = dance_keys.reduce_ik_legs(pose, contacts, fps=fps, preferred=preferred, tolerance=tolerance)
    if keyed_tracks is not None:
        keyed_tracks.update({t.name: t for t in tracks})
    return leg_ik.target_curves(legs, retarget, {t.name: t for t in tracks}, pose.shape[0],
                                frame_offset=float(frame_start))


def reduced_tolerance(tolerance, retarget):
    """The key tolerance that leaves room for Blender's playback of MMD's curves (``mmd_fcurves``)."""
    from dataclasses import replace

    from ..core.motion.keyreduce import Tolerance
    from . import mmd_fcurves

    tolerance = tolerance or Tolerance()
    return replace(tolerance, rotation_deg=tolerance.rotation_deg - mmd_fcurves.ROTATION_TOLERANCE_DEG,
                   position=tolerance.position - 2.0 * mmd_fcurves.LOCATION_TOLERANCE / retarget.scale,
                   blender_deg=mmd_fcurves.ROTATION_TOLERANCE_DEG)


def _reduced_curves(retarget, pose, frame_start, fps, grid, time_offset, tolerance, keyed_tracks=None):
    """F-curve keys of the reduced dance and the rig channels they play (see write_pose_keyframes)."""
    from ..core.motion import dance_keys
    from . import mmd_fcurves

    # the same keys must play in Blender: segments Blender's component-wise quaternion curves
    # follow within the import's tolerance (see core.motion.keysegments), which the reduction leaves room for
    tolerance = reduced_tolerance(tolerance, retarget)
    reduced = dance_keys.reduce_pose(pose, fps=fps, grid=grid, time_offset=time_offset, tolerance=tolerance)
    tracks = {t.name: t for t in dance_keys.reduced_bone_tracks(reduced, pose)}
    if keyed_tracks is not None:
        keyed_tracks.update(tracks)
    played = dance_keys.playback_pose(tracks, np.arange(pose.shape[0], dtype=float))
    channels = retarget.solve_pose(played)
    curves, _ = mmd_fcurves.track_fcurves(retarget, channels, tracks, played[:, :3], frame_offset=float(frame_start))
    return curves, channels
