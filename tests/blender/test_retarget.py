# SPDX-License-Identifier: GPL-3.0-or-later
"""Bone names of other rigs, and dances moved onto them through each bone's rest orientation."""
import numpy as np
import pytest

import bpy

from dances import synthetic_pose
from machinedancing.blender import pose_keyframes
from machinedancing.blender.armature import create_standard_armature
from machinedancing.blender.retarget import ROLES, BoneMappingError, auto_map
from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import STANDARD
from rigs import (MIXAMO_ROLES, build_armature, mixamo_tpose, world_delta_rotations, world_directions)

SIDED = {"肩": "shoulder", "腕": "arm", "ひじ": "elbow", "手首": "wrist", "足": "leg", "ひざ": "knee", "足首": "ankle"}


def _expect(mapping, names_by_role):
    for role, name in names_by_role.items():
        assert mapping.bones.get(role) == name, (role, mapping.bones.get(role), name)


def test_japanese_mmd_names_and_lr_suffix_forms():
    from machinedancing.core.motion.skeleton import STANDARD

    m = auto_map(list(STANDARD.names) + ["左腕捩", "グルーブ", "腰"])
    assert m.family == "mmd" and set(m.bones) == set(ROLES)
    assert all(m.bones[r] == r for r in ROLES)
    lr = ["センター", "上半身", "上半身2", "首", "頭", "下半身"] + [
        f"{stem}.{s}" for stem in SIDED for s in "LR"]
    m = auto_map(lr)
    _expect(m, {"左腕": "腕.L", "右ひざ": "ひざ.R", "上半身2": "上半身2"})
    assert not m.missing_required


def test_mmd_tools_english_names():
    names = ["Center", "UpperBody", "UpperBody2", "Neck", "Head", "LowerBody"] + [
        f"{w}.{s}" for w in ("Shoulder", "Arm", "Elbow", "Wrist", "Leg", "Knee", "Ankle") for s in "LR"]
    m = auto_map(names)
    _expect(m, {"センター": "Center", "上半身2": "UpperBody2", "左足": "Leg.L", "右手首": "Wrist.R",
                "左ひざ": "Knee.L"})
    pmx = ["center", "upper body", "upper body2", "neck", "head", "lower body"] + [
        f"{w}_{s}" for w in ("shoulder", "arm", "elbow", "wrist", "leg", "knee", "ankle") for s in "LR"]
    _expect(auto_map(pmx), {"上半身": "upper body", "左足": "leg_L", "右ひじ": "elbow_R"})


def test_mixamo_names_with_any_prefix():
    for prefix in ("mixamorig:", "mixamorig1:", "mixamorig_", ""):
        names = [prefix + n for n in list(MIXAMO_ROLES.values()) + ["Spine1", "LeftToeBase", "LeftHandIndex1"]]
        m = auto_map(names)
        assert m.family == "mixamo"
        _expect(m, {r: prefix + n for r, n in MIXAMO_ROLES.items()})
        assert "センター" not in m.bones  # the hips carry the translation


def test_rigify_deform_bones():
    names = ["DEF-spine", "DEF-spine.001", "DEF-spine.002", "DEF-spine.003", "DEF-spine.004", "DEF-spine.005",
             "DEF-spine.006", "ORG-spine", "MCH-torso"]
    for s in "LR":
        names += [f"DEF-shoulder.{s}", f"DEF-upper_arm.{s}", f"DEF-upper_arm.{s}.001", f"DEF-forearm.{s}",
                  f"DEF-forearm.{s}.001", f"DEF-hand.{s}", f"DEF-thigh.{s}", f"DEF-thigh.{s}.001",
                  f"DEF-shin.{s}", f"DEF-shin.{s}.001", f"DEF-foot.{s}", f"DEF-toe.{s}", f"ORG-hand.{s}"]
    m = auto_map(names)
    assert m.family == "rigify"
    _expect(m, {"下半身": "DEF-spine", "上半身": "DEF-spine.001", "上半身2": "DEF-spine.003", "首": "DEF-spine.004",
                "頭": "DEF-spine.006", "左腕": "DEF-upper_arm.L", "右ひじ": "DEF-forearm.R", "左足": "DEF-thigh.L",
                "右ひざ": "DEF-shin.R", "左足首": "DEF-foot.L"})


def test_vrm_and_vroid_names():
    vrm = ["hips", "spine", "chest", "upperChest", "neck", "head"] + [
        f"{side}{n}" for side in ("left", "right")
        for n in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "Toes")]
    m = auto_map(vrm)
    _expect(m, {"下半身": "hips", "上半身": "spine", "上半身2": "upperChest", "左腕": "leftUpperArm",
                "右ひじ": "rightLowerArm", "左ひざ": "leftLowerLeg"})
    vroid = ["J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_UpperChest", "J_Bip_C_Neck",
             "J_Bip_C_Head"] + [f"J_Bip_{s}_{n}" for s in "LR"
                                for n in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg",
                                          "Foot", "ToeBase")]
    m = auto_map(vroid)
    assert m.family == "vroid"
    _expect(m, {"上半身2": "J_Bip_C_UpperChest", "左腕": "J_Bip_L_UpperArm", "右足": "J_Bip_R_UpperLeg"})


def test_common_lr_names():
    names = ["root", "hips", "spine", "chest", "neck", "head"] + [
        f"{n}.{s}" for n in ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot") for s in "LR"]
    m = auto_map(names)
    _expect(m, {"下半身": "hips", "上半身2": "chest", "左腕": "upper_arm.L", "右ひじ": "forearm.R",
                "左足": "thigh.L", "右ひざ": "shin.R", "左足首": "foot.L"})
    m = auto_map(["Hips", "Spine", "Head"] + [f"{s}_{n}" for s in "LR" for n in ("UpperArm", "ForeArm",
                                                                                    "Thigh", "Calf")])
    _expect(m, {"左腕": "L_UpperArm", "右ひざ": "R_Calf"})
    assert not m.missing_required


def test_missing_required_bone_is_named_and_no_match_says_what_to_do():
    names = ["hips", "spine", "head"] + [f"{n}.{s}" for n in ("upper_arm", "forearm", "thigh") for s in "LR"]
    m = auto_map(names)
    with pytest.raises(BoneMappingError, match="左ひざ \\(knee.L\\).*右ひざ \\(knee.R\\)"):
        m.check("Rig")
    with pytest.raises(BoneMappingError, match="no bone matches.*MachineDancing panel"):
        auto_map(["Bone", "Bone.001", "Bone.002"]).check("Rig")


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


@pytest.mark.parametrize("object_rotation", [(0.0, 0.0, 0.0), (np.pi / 2, 0.0, 0.0)])
def test_tpose_mixamo_copy_dances_like_the_standard_armature(scene, object_rotation):
    """Bone directions on a T-pose rig with Mixamo names and other rolls match within 2 degrees.

    The second case rests its bones Y-up inside an object turned 90° about X (as FBX
    imports are): the rig's own facing is found from its joints.
    """
    std = create_standard_armature(with_mannequin=False)
    rig = mixamo_tpose(object_rotation=(0.0, 0.0, 0.0))
    if object_rotation != (0.0, 0.0, 0.0):   # same world rest, bones stored Y-up inside a rotated object
        rig = _rotated_copy(rig, object_rotation)
    pose = synthetic_pose(30, seed=9, amplitude=0.9)
    pose_keyframes.write_pose_keyframes(std, pose)
    pose_keyframes.write_pose_keyframes(rig, pose)
    roles = [r for r in MIXAMO_ROLES if r != "下半身"]
    for f in (1, 8, 19, 30):
        scene.frame_set(f)
        d_std = world_directions(std, roles)
        d_rig = world_directions(rig, ["mixamorig:" + MIXAMO_ROLES[r] for r in roles])
        worst = _angle_deg(d_std, d_rig).max()
        assert worst < 2.0, (f, worst)
        # the hips bone points up where 下半身 points down: compare their world rotations instead
        q_std = world_delta_rotations(std, ["下半身"])
        q_rig = world_delta_rotations(rig, ["mixamorig:Hips"])
        assert np.degrees(quat.angle_between(q_std, q_rig)).max() < 2.0
    # and at rest (frame 0 is before the keys: hold), the T-pose arms are brought down into MMD's A-pose
    scene.frame_set(1)
    arm = world_directions(rig, ["mixamorig:LeftArm"])[0]
    assert arm[2] < -0.3   # pointing down-out, not horizontal


def _rotated_copy(rig, rotation):
    """The same bones stored in a rotated frame, inside an object rotated back: the same world rest."""
    from mathutils import Euler

    r = Euler(rotation).to_matrix().to_4x4()
    inv = r.inverted()
    bones = []
    for b in rig.data.bones:
        head = inv @ b.head_local
        tail = inv @ b.tail_local
        bones.append((b.name, b.parent.name if b.parent else None, tuple(head), tuple(tail), 0.7))
    name = rig.name
    bpy.data.objects.remove(rig)
    return build_armature(name + "Rot", bones, rotation_euler=rotation)


def test_translation_scales_with_the_rigs_leg_length(scene):
    std = create_standard_armature(with_mannequin=False)
    big = mixamo_tpose(scale_body=1.5)
    pose = synthetic_pose(10, seed=2)
    pose_keyframes.write_pose_keyframes(std, pose)
    pose_keyframes.write_pose_keyframes(big, pose)
    scene.frame_set(5)
    rest_std = std.data.bones["センター"].head_local
    rest_big = big.data.bones["mixamorig:Hips"].head_local
    d_std = np.array(std.pose.bones["センター"].head - rest_std)
    d_big = np.array(big.pose.bones["mixamorig:Hips"].head - rest_big)
    np.testing.assert_allclose(d_big, 1.5 * d_std, rtol=1e-4, atol=1e-6)


def _no_chest_rig():
    """The standard bones without 上半身2 (上半身 reaches the neck)."""
    from machinedancing.blender.armature import STANDARD_TAILS_MMD, mmd_to_blender_positions
    from machinedancing.core.motion.skeleton import STANDARD

    heads = mmd_to_blender_positions(STANDARD.rest_heads)
    tails = mmd_to_blender_positions(STANDARD_TAILS_MMD)
    bones = []
    for j, name in enumerate(STANDARD.names):
        if name == "上半身2":
            continue
        parent = STANDARD.names[STANDARD.parents[j]] if STANDARD.parents[j] >= 0 else None
        parent = "上半身" if parent == "上半身2" else parent
        tail = heads[STANDARD.index("首")] if name == "上半身" else tails[j]
        bones.append((name, parent, heads[j], tail, 0.3))
    return build_armature("NoChest", bones)


def test_a_rig_without_the_optional_chest_bone_keeps_every_other_bone_direction(scene):
    """上半身2 missing: its turn is folded into 上半身 (the spine reaches the neck), and every
    other mapped bone still points where it points on the standard armature."""
    rig = _no_chest_rig()
    mapping = auto_map(rig.data.bones.keys())
    assert "上半身2" not in mapping.bones and not mapping.missing_required
    std = create_standard_armature(with_mannequin=False)
    pose = synthetic_pose(30, seed=9, amplitude=0.9)
    pose_keyframes.write_pose_keyframes(std, pose)
    pose_keyframes.write_pose_keyframes(rig, pose)
    roles = [r for r in ROLES if r not in ("センター", "下半身", "上半身", "上半身2")]
    for f in (1, 12, 30):
        scene.frame_set(f)
        assert _angle_deg(world_directions(std, roles), world_directions(rig, roles)).max() < 2.0, f


def _solve_from_world(retarget, world_rot_mmd, heads_mmd):
    """The reference for ``Retarget.solve_pose``: every mapped bone's channels composed from the MMD
    world rotations ``(T, J, 4)`` and heads ``(T, J, 3)`` (the orientation
    ``G ⊗ W_src ⊗ G⁻¹ ⊗ align ⊗ rest`` of each mapped bone, its basis relative to its parent
    anchor's; see ``Retarget._solve_plan``), the translation bone's location from its chain's heads."""
    from machinedancing.blender.armature import mmd_to_blender_quaternions
    from machinedancing.blender.retarget import BoneChannels

    rig = retarget.rig
    T = world_rot_mmd.shape[0]
    mapped, src, post, parent_anchor, d_inv, anchor, const = retarget._solve_plan()
    world_b = mmd_to_blender_quaternions(world_rot_mmd[:, src])              # (T, n, 4), Blender world
    q = quat.multiply(quat.multiply(retarget._g, world_b), post)             # pose orientations (T, n, 4)
    q_parent = np.where((parent_anchor >= 0)[None, :, None], q[:, np.maximum(parent_anchor, 0)],
                        quat.identity())
    basis = quat.multiply(d_inv, quat.multiply(quat.conjugate(q_parent), q))
    basis = quat.make_continuous(quat.normalize(basis), axis=0)
    out = {}
    for k, i in enumerate(mapped):
        name = rig.names[i]
        loc = (retarget._translation(i, lambda a: q[:, a], anchor, const,
                                     heads_mmd[:, STANDARD.index(retarget.translation_role)], T)
               if name == retarget.translation_bone else None)
        out[name] = BoneChannels(basis[:, k], loc)
    return out


@pytest.mark.parametrize("make_rig", [lambda: create_standard_armature(with_mannequin=False),
                                      lambda: mixamo_tpose(object_rotation=(0.3, 0.0, 0.5)), _no_chest_rig],
                         ids=["standard", "mixamo T-pose turned", "no chest"])
def test_solve_pose_equals_solving_the_world_rotations_and_heads(scene, make_rig):
    """solve_pose's shortcut (each basis from the pose's rotations between two roles, one constant
    map per bone) gives what composing the pose's world rotations and heads gives."""
    from machinedancing.blender.properties import bone_map_for
    from machinedancing.blender.retarget import Retarget, RigRest
    from machinedancing.core.motion.retarget import pose_to_world

    rig = make_rig()
    pose = synthetic_pose(40, seed=4, amplitude=1.4)
    retarget = Retarget(RigRest.from_object(rig), bone_map_for(rig))
    fast = retarget.solve_pose(pose)
    full = _solve_from_world(retarget, *pose_to_world(pose))
    assert fast.keys() == full.keys() and len(fast) >= 15
    for bone, ch in full.items():
        np.testing.assert_allclose(fast[bone].rotation, ch.rotation, rtol=0, atol=1e-12, err_msg=bone)
        if ch.location is None:
            assert fast[bone].location is None
        else:
            np.testing.assert_allclose(fast[bone].location, ch.location, rtol=0, atol=1e-12, err_msg=bone)
