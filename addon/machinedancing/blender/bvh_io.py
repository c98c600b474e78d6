# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH motion capture import onto any humanoid armature, through the standard MMD skeleton.

The core reads and retargets the capture (:mod:`..core.motion.bvh_retarget`: the
capture's joints -> the standard skeleton's 79-d pose, by world direction and
twist), then the pose goes onto the armature exactly as an imported VMD's does
(:func:`.pose_keyframes.write_pose_keyframes`, the armature's bone map): keys on every
scene frame in a new action, the previous action kept (fake user, muted NLA
track).  The capture's first frame lands on scene frame 1; it is sampled at the
scene's frame rate.  Everything that can fail is checked before the scene changes.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy

from . import pose_keyframes
from .armature import create_standard_armature
from .vmd_import import _remove_armature as remove_created_armature  # the VMD import's own clean-up

#: Scene frame of the capture's first frame.
FRAME_START = 1


@dataclass
class BvhImportResult:
    """What :func:`import_bvh` made: the armature, its new action, the frames and the rate sampled."""

    armature: object
    action: object
    frame_range: tuple[int, int]     # scene frames
    fps: float                       # samples per second (the scene's frame rate)
    capture_joints: int              # joints in the file
    mapped: dict                     # standard role -> capture joint


def scene_fps(scene) -> float:
    """The scene's frame rate (``render.fps / render.fps_base``)."""
    return float(scene.render.fps) / float(scene.render.fps_base or 1.0)


def import_bvh(path, armature_obj=None, *, context=None, bone_map=None, joint_map=None,
               action_name: str | None = None, progress=None, plant_feet: bool = False) -> BvhImportResult:
    """Import a BVH capture as a new action on ``armature_obj`` (a new standard armature when None).

    Args:
        path: the .bvh file.
        armature_obj: any humanoid armature, or None to create the standard one.
        context: Blender context (``bpy.context`` when None).
        bone_map: the armature's role -> bone mapping (its stored / automatic one when None).
        joint_map: a joint map file (TOML) for capture joint names the matching does not know.
        action_name: the new action's name (the file's stem when None).
        progress: optional ``progress(fraction, message)``.
        plant_feet: plant the feet as Generate Dance does (captures skate too:
            :func:`..core.motion.foot_planting.plant_feet`; the legs keyed through the rig's MMD leg IK
            as Generate Dance keys them, or their solution as FK on a rig without it).

    Raises:
        UserInputError: an unreadable file, capture joints or armature bones that do not map,
            a capture too long (nothing in the scene changed).
    """
    from ..core.motion.bvh_retarget import load_capture, sample_times
    from .properties import bone_map_for, checked_bone_map

    context = context or bpy.context
    progress = progress or (lambda f, m: None)
    path = Path(path)
    progress(0.0, f"reading {path.name}")
    capture = load_capture(path, joint_map)
    rig_map = checked_bone_map(armature_obj, bone_map)
    fps = scene_fps(context.scene)
    progress(0.3, "retargeting onto the standard skeleton")
    pose = capture.poses_at(sample_times(capture, fps))
    contacts = None
    if plant_feet:
        from ..core.motion.foot_planting import plant_feet as plant

        progress(0.45, "planting the feet")
        planted = plant(pose, fps)
        pose, contacts = planted.pose, planted.contacts
    T = pose.shape[0]
    progress(0.6, "writing keys")
    created = armature_obj is None
    if created:
        armature_obj = create_standard_armature(context)
        rig_map = bone_map_for(armature_obj)
    try:
        action = pose_keyframes.write_pose_keyframes(armature_obj, pose, frame_start=FRAME_START,
                                                action_name=action_name or path.stem, bone_map=rig_map,
                                                contacts=contacts)
    except BaseException:
        if created:
            remove_created_armature(armature_obj)
        raise
    scene = context.scene
    last = FRAME_START + T - 1
    if scene.frame_end < last:
        scene.frame_end = last
    progress(1.0, "done")
    return BvhImportResult(armature_obj, action, (FRAME_START, last), fps, capture.motion.num_joints,
                           dict(capture.bone_map.bones))


__all__ = ["FRAME_START", "BvhImportResult", "import_bvh", "scene_fps"]
