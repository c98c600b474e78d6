# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD import onto any humanoid armature.

The core bakes the motion (``bake.bake_motion`` at every VMD frame:
全ての親/グルーブ/腰 and twist bones folded, leg IK solved by the core's
MMD-style CCD into FK rotations), so the armature reproduces the core's FK
joints at every frame.  On a rig with MMD leg IK (:mod:`.leg_ik`: the standard
armature, mmd_tools models) a motion whose leg IK is on also keys the IK target
bones where MMD's IK put the ankles and toes (where the file's 足ＩＫ / つま先ＩＫ
are, when the legs reach them) and the IK on (as the file switches it):
Blender's IK, starting from the solved legs, keeps them, and the user moves a
foot by its target; elsewhere the IK constraints are keyed off.  The baked pose goes
through :class:`.retarget.Retarget` (bone-local conversion through each bone's
rest; any rig).  VMD frame f is Blender frame f + 1.

Keys stay sparse where the file's own keys reproduce the bake
(:func:`.mmd_fcurves.track_fcurves`): a bone's keys sit on its VMD keys and each
VMD bezier becomes free F-curve handles as mmd_tools makes them, the rotation
handles refitted to Blender's component-wise interpolation, long turns halved,
and motion that is not the bone's own track (folded or IK-driven) keyed every
frame where it differs, all within :data:`.mmd_fcurves.ROTATION_TOLERANCE_DEG` /
:data:`.mmd_fcurves.LOCATION_TOLERANCE` of the bake.

Export: :mod:`.vmd_export`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import bpy

from ..core.errors import VmdFormatError
from . import keyframes, leg_ik, mmd_fcurves
from .armature import create_standard_armature
from .retarget import BoneMap, Retarget, RigRest

__all__ = ["FRAME_OFFSET", "ImportResult", "import_vmd"]


#: Blender frame of VMD frame 0.
FRAME_OFFSET = 1


@dataclass
class ImportResult:
    """What :func:`import_vmd` made: the armature, its new action and key statistics."""

    armature: object
    action: object
    frame_range: tuple[int, int]   # Blender frames
    sparse_keys: int               # keys written
    dense_keys: int                # keys a key-per-frame import would have written


def _bake_all_frames(motion, path):
    from ..core.motion import bake

    if motion.bones.shape[0] == 0:
        raise VmdFormatError("the file has no bone keys; choose a dance motion (not a camera or face motion)",
                             path=path)
    last = int(motion.bones["frame"].max())         # the last key of any bone (fingers too)
    tracks = motion.bone_tracks(names=bake.source_bone_names())    # the bones the bake and the keys read
    if last + 1 > bake.MAX_SAMPLES:   # checked before allocating anything per frame
        raise VmdFormatError(f"its last bone key is at frame {last} ({last / 30.0 / 3600.0:.1f} h at 30 fps), "
                             f"longer than one import takes ({bake.MAX_SAMPLES} frames); cut the motion in MMD "
                             "or a VMD editor and import the parts", path=path, section="bone keys")
    pose, goals = bake.bake_poses(motion, np.arange(last + 1, dtype=float), tracks=tracks, ik_goals=True)
    return tracks, np.asarray(pose, dtype=float), goals


def import_vmd(path, armature_obj=None, *, context=None, bone_map: BoneMap | None = None,
               action_name: str | None = None, progress=None, timings: dict | None = None) -> ImportResult:
    """Import a VMD dance as a new action on ``armature_obj`` (a new standard armature when None).

    Args:
        path: the .vmd file.
        armature_obj: any humanoid armature, or None to create the standard one.
        context: Blender context (``bpy.context`` when None).
        bone_map: role -> bone mapping (the object's stored / automatic mapping when None).
        action_name: the new action's name (the file's stem when None).
        progress: optional ``progress(fraction, message)``.
        timings: optional dict; seconds spent are added under "read", "bake", "retarget",
            "keys" and "write".

    Returns:
        :class:`ImportResult`.  Raises :class:`~..core.errors.UserInputError` (nothing changed)
        for an unreadable file or an armature whose bones do not map.
    """
    from ..core.motion import vmd_file
    from ..core.model.generation import Laps
    from .properties import bone_map_for, checked_bone_map

    context = context or bpy.context
    progress = progress or (lambda f, m: None)
    lap = Laps(timings)
    path = Path(path)
    progress(0.0, f"reading {path.name}")
    motion = vmd_file.read_vmd(path)
    rig_map = checked_bone_map(armature_obj, bone_map)
    lap("read")
    progress(0.1, "baking the motion (IK, folded bones)")
    tracks, pose, goals = _bake_all_frames(motion, path)
    T = pose.shape[0]
    lap("bake")
    progress(0.6, "converting to the armature")
    created = armature_obj is None
    if created:
        armature_obj = create_standard_armature(context)
        rig_map = bone_map_for(armature_obj)
    try:
        retarget = Retarget(RigRest.from_object(armature_obj), rig_map)
        channels = retarget.solve_pose(pose)
        lap("retarget")
        curves, n_keys = mmd_fcurves.track_fcurves(retarget, channels, tracks, pose[:, :3],
                                                   frame_offset=float(FRAME_OFFSET))
        more, targets, skip = _ik_leg_curves(armature_obj, retarget, motion, tracks, goals, T)
        curves += more
        curves += keyframes.ik_influence_curves(armature_obj, channels.keys(), float(FRAME_OFFSET), skip=skip)
        lap("keys")
        progress(0.9, "writing keys")
        action = keyframes.write_action(armature_obj, action_name or path.stem, curves)
        # after the keys: a failed write changes nothing
        keyframes.prepare_bones(armature_obj, list(channels) + targets)
        lap("write")
    except BaseException:
        if created:
            _remove_armature(armature_obj)
        raise
    scene = context.scene
    if scene.frame_end < T - 1 + FRAME_OFFSET:
        scene.frame_end = T - 1 + FRAME_OFFSET
    dense = sum(4 * T + (3 * T if ch.location is not None else 0) for ch in channels.values())
    progress(1.0, "done")
    return ImportResult(armature_obj, action, (FRAME_OFFSET, T - 1 + FRAME_OFFSET), n_keys, dense)


def _ik_leg_curves(obj, retarget, motion, tracks, goals, T: int) -> tuple[list, list, set]:
    """The keys of a rig's MMD leg IK (:mod:`.leg_ik`) playing a VMD whose leg IK is on at some frame:
    the target bones where the file's IK bones are (``goals``, {IK bone: (T, 3)} world heads; its
    tracks' keys and curves), and the constraints on and off as the file's property frames switch
    them.  With the legs' FK keys (what MMD's IK solved) Blender's IK has nothing left to do where
    the legs reach the goals and keeps MMD's legs, and the user moves a foot by its target.
    Returns (F-curve keys, target bones keyed, the constraints keyed), nothing for a rig without leg
    IK or a file whose leg IK is off throughout."""
    legs = leg_ik.find_leg_ik(obj, retarget)
    frames = np.arange(T, dtype=float)
    on = {ik: motion.ik_enabled(ik, frames) for ik in (legs.targets if legs is not None else ())}
    if legs is None or not any(v.any() for v in on.values()):
        return [], [], set()
    curves = leg_ik.target_curves(legs, retarget, tracks, T, frame_offset=float(FRAME_OFFSET), goals=goals,
                                  turned=True)
    curves += leg_ik.ik_state_curves(obj, legs, frames + FRAME_OFFSET, on)
    return curves, list(legs.targets.values()), legs.constraint_ids


def _remove_armature(obj) -> None:
    data = obj.data
    for child in list(obj.children):
        mesh = child.data
        bpy.data.objects.remove(child)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    bpy.data.objects.remove(obj)
    if data.users == 0:
        bpy.data.armatures.remove(data)
