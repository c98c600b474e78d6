# SPDX-License-Identifier: GPL-3.0-or-later
"""Test rigs: the standard armature with other rolls, and a Mixamo-style T-pose copy."""
from __future__ import annotations

import numpy as np

import bpy

from machinedancing.blender.armature import STANDARD_TAILS_MMD, mmd_to_blender_positions
from machinedancing.core.motion.skeleton import STANDARD


def build_armature(name: str, bones, *, location=(0.0, 0.0, 0.0), rotation_euler=(0.0, 0.0, 0.0), scale=1.0):
    """An armature from ``bones``: (name, parent or None, head (3,), tail (3,), roll) in Blender metres."""
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    obj.rotation_euler = rotation_euler
    obj.scale = (scale, scale, scale)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    with bpy.context.temp_override(active_object=obj, object=obj):
        bpy.ops.object.mode_set(mode="EDIT")
        made = {}
        for bname, parent, head, tail, roll in bones:
            eb = data.edit_bones.new(bname)
            eb.head, eb.tail, eb.roll = head, tail, roll
            eb.use_connect = False
            made[bname] = eb
        for bname, parent, *_ in bones:
            if parent is not None:
                made[bname].parent = made[parent]
        bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def standard_with_rolls(name: str = "Rolled", seed: int = 1):
    """The standard bones (same names, heads, tails, hierarchy) with random rolls."""
    rng = np.random.default_rng(seed)
    heads = mmd_to_blender_positions(STANDARD.rest_heads)
    tails = mmd_to_blender_positions(STANDARD_TAILS_MMD)
    bones = []
    for j, n in enumerate(STANDARD.names):
        p = STANDARD.parents[j]
        bones.append((n, STANDARD.names[p] if p >= 0 else None, heads[j], tails[j], float(rng.uniform(-3, 3))))
    return build_armature(name, bones)


#: Mixamo names of the roles in the T-pose copy.
MIXAMO_ROLES = {
    "下半身": "Hips", "上半身": "Spine", "上半身2": "Spine2", "首": "Neck", "頭": "Head",
    "左肩": "LeftShoulder", "左腕": "LeftArm", "左ひじ": "LeftForeArm", "左手首": "LeftHand",
    "右肩": "RightShoulder", "右腕": "RightArm", "右ひじ": "RightForeArm", "右手首": "RightHand",
    "左足": "LeftUpLeg", "左ひざ": "LeftLeg", "左足首": "LeftFoot",
    "右足": "RightUpLeg", "右ひざ": "RightLeg", "右足首": "RightFoot",
}


def mixamo_tpose(name: str = "MixamoTPose", *, prefix: str = "mixamorig:", seed: int = 2, scale_body: float = 1.0,
                 object_rotation=(0.0, 0.0, 0.0)):
    """A Mixamo-style copy of the standard skeleton resting in a T-pose.

    Same joint heights as the standard armature (legs identical, spine with an
    extra Spine1 between Spine and Spine2), arms straight out along ±X from the
    shoulder joint, a Hips root bone pointing up (Mixamo's), random rolls.
    ``scale_body`` scales the whole rig (the dance's translation follows the leg length).
    """
    rng = np.random.default_rng(seed)
    h = {n: mmd_to_blender_positions(STANDARD.rest_heads[i]) * scale_body for i, n in enumerate(STANDARD.names)}
    t = {n: mmd_to_blender_positions(STANDARD_TAILS_MMD[i]) * scale_body for i, n in enumerate(STANDARD.names)}
    P = prefix

    def roll():
        return float(rng.uniform(-3, 3))

    hips_head = 0.5 * (h["左足"] + h["右足"]) + np.array([0.0, 0.0, 0.03]) * scale_body
    spine1 = 0.5 * (h["上半身"] + h["上半身2"])
    bones = [
        (P + "Hips", None, hips_head, h["上半身"], roll()),
        (P + "Spine", P + "Hips", h["上半身"], spine1, roll()),
        (P + "Spine1", P + "Spine", spine1, h["上半身2"], roll()),
        (P + "Spine2", P + "Spine1", h["上半身2"], h["首"], roll()),
        (P + "Neck", P + "Spine2", h["首"], h["頭"], roll()),
        (P + "Head", P + "Neck", h["頭"], t["頭"], roll()),
    ]
    for side, word, sign in (("左", "Left", 1.0), ("右", "Right", -1.0)):
        arm0 = h[side + "腕"]
        l_arm = np.linalg.norm(h[side + "ひじ"] - h[side + "腕"])
        l_fore = np.linalg.norm(h[side + "手首"] - h[side + "ひじ"])
        l_hand = np.linalg.norm(t[side + "手首"] - h[side + "手首"])
        x = np.array([sign, 0.0, 0.0])
        elbow, wrist = arm0 + l_arm * x, arm0 + (l_arm + l_fore) * x
        bones += [
            (P + word + "Shoulder", P + "Spine2", h[side + "肩"], arm0, roll()),
            (P + word + "Arm", P + word + "Shoulder", arm0, elbow, roll()),
            (P + word + "ForeArm", P + word + "Arm", elbow, wrist, roll()),
            (P + word + "Hand", P + word + "ForeArm", wrist, wrist + l_hand * x, roll()),
            (P + word + "UpLeg", P + "Hips", h[side + "足"], h[side + "ひざ"], roll()),
            (P + word + "Leg", P + word + "UpLeg", h[side + "ひざ"], h[side + "足首"], roll()),
            (P + word + "Foot", P + word + "Leg", h[side + "足首"], h[side + "つま先"], roll()),
            (P + word + "ToeBase", P + word + "Foot", h[side + "つま先"], t[side + "つま先"], roll()),
        ]
    return build_armature(name, bones, rotation_euler=object_rotation)


def world_heads(obj, names) -> np.ndarray:
    """(N, 3) evaluated world heads of pose bones."""
    mw = obj.matrix_world
    return np.array([tuple(mw @ obj.pose.bones[n].head) for n in names])


def world_directions(obj, names) -> np.ndarray:
    """(N, 3) unit head -> tail directions of pose bones in world space."""
    mw = obj.matrix_world
    d = np.array([tuple((mw @ obj.pose.bones[n].tail) - (mw @ obj.pose.bones[n].head)) for n in names])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def world_delta_rotations(obj, names) -> np.ndarray:
    """(N, 4) x,y,z,w world rotation of each pose bone relative to its rest."""
    out = []
    mw = obj.matrix_world.to_quaternion()
    for n in names:
        pb = obj.pose.bones[n]
        q = mw @ (pb.matrix.to_quaternion() @ pb.bone.matrix_local.to_quaternion().inverted()) @ mw.inverted()
        out.append((q.x, q.y, q.z, q.w))
    return np.array(out)
