# SPDX-License-Identifier: GPL-3.0-or-later
"""Writing pose sequences as keyframes: bulk keys, new actions, earlier work kept."""
import numpy as np
import pytest

import bpy

from dances import synthetic_pose
from machinedancing.blender import keyframes, pose_keyframes
from machinedancing.blender.armature import create_standard_armature, mmd_to_blender_positions
from machinedancing.core.motion.skeleton import POSE_BONES, STANDARD
from rigs import standard_with_rolls, world_heads

FK_JOINTS = [n for n in STANDARD.names if "ＩＫ" not in n]


def _fcurves(obj):
    return keyframes.action_fcurves(obj.animation_data.action, obj)


def _check_joints(obj, pose, frame_start, frames, tol):
    expected = mmd_to_blender_positions(STANDARD.joints_from_pose(pose))
    idx = [STANDARD.index(n) for n in FK_JOINTS]
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        got = world_heads(obj, FK_JOINTS)
        worst = max(worst, float(np.abs(got - expected[f - frame_start][idx]).max()))
    assert worst < tol, worst
    return worst


def test_one_quaternion_key_per_bone_per_frame_and_exact_fk(scene):
    obj = create_standard_armature()
    pose = synthetic_pose(75, seed=3)
    action = pose_keyframes.write_pose_keyframes(obj, pose, frame_start=11, action_name="my song")
    assert action.name == "my song" and obj.animation_data.action == action
    curves = list(_fcurves(obj))
    paths = {(fc.data_path, fc.array_index) for fc in curves}
    for bone in POSE_BONES:
        for i in range(4):
            assert (keyframes.rotation_path(bone), i) in paths
        assert obj.pose.bones[bone].rotation_mode == "QUATERNION"
    assert {(keyframes.location_path("センター"), i) for i in range(3)} <= paths
    # the standard armature's 4 leg IK constraints keyed off: the FK keys drive the legs
    influence = [fc for fc in curves if fc.data_path.endswith(".influence")]
    assert len(influence) == 4 and all([kp.co[1] for kp in fc.keyframe_points] == [0.0] for fc in influence)
    curves = [fc for fc in curves if fc not in influence]
    assert len(curves) == 4 * 20 + 3
    for fc in curves:
        frames = np.array([kp.co[0] for kp in fc.keyframe_points])
        np.testing.assert_array_equal(frames, np.arange(11, 86))
        assert all(kp.interpolation == "LINEAR" for kp in fc.keyframe_points)
    _check_joints(obj, pose, 11, [11, 30, 52, 85], 1e-5)


def test_rolls_do_not_change_the_dance(scene):
    obj = standard_with_rolls()
    pose = synthetic_pose(40, seed=4)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1)
    _check_joints(obj, pose, 1, [1, 17, 40], 1e-5)


def test_object_transform_is_honoured(scene):
    obj = create_standard_armature()
    obj.location = (1.0, -2.0, 0.5)
    obj.rotation_euler = (0.0, 0.0, 1.2)
    pose = synthetic_pose(20, seed=5)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1)
    expected = mmd_to_blender_positions(STANDARD.joints_from_pose(pose))
    idx = [STANDARD.index(n) for n in FK_JOINTS]
    bpy.context.scene.frame_set(7)
    mw = np.array(obj.matrix_world)
    got = world_heads(obj, FK_JOINTS)
    exp = expected[6][idx] @ mw[:3, :3].T + mw[:3, 3]
    assert np.abs(got - exp).max() < 1e-5


def test_reduced_keys_are_sparse_bezier_keys_that_keep_the_pose(scene):
    obj = create_standard_armature()
    pose = synthetic_pose(90, seed=6)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    curves = list(_fcurves(obj))
    rotation_w = [fc for fc in curves if fc.data_path.endswith("rotation_quaternion") and fc.array_index == 0]
    assert len(rotation_w) == 20
    counts = [len(fc.keyframe_points) for fc in rotation_w]
    assert max(counts) < 45 and sorted(counts)[1] >= 2        # only the centre's (unused) rotation holds
    assert any(kp.interpolation == "BEZIER" and kp.handle_right_type == "FREE"
               for fc in rotation_w for kp in fc.keyframe_points)
    # every bone within 1° of its pose: joints within 1° x the 1.6 m of the longest chain
    _check_joints(obj, pose, 1, range(1, 91), 0.03)


def test_previous_action_is_kept_and_generating_twice_keeps_both(scene):
    obj = create_standard_armature()
    first = pose_keyframes.write_pose_keyframes(obj, synthetic_pose(10, seed=1), action_name="dance")
    second = pose_keyframes.write_pose_keyframes(obj, synthetic_pose(12, seed=2), action_name="dance")
    third = pose_keyframes.write_pose_keyframes(obj, synthetic_pose(14, seed=3), action_name="dance")
    assert len({first.name, second.name, third.name}) == 3
    assert obj.animation_data.action == third
    assert first.use_fake_user and second.use_fake_user
    tracks = obj.animation_data.nla_tracks
    assert [t.strips[0].action for t in tracks] == [first, second]
    assert all(t.mute for t in tracks)
    # the kept actions still hold their keys
    for act, n in ((first, 10), (second, 12)):
        fcs = keyframes.action_fcurves(act, obj) if not keyframes.SLOTTED_ACTIONS else None
        if fcs is None:
            from bpy_extras import anim_utils
            fcs = anim_utils.action_get_channelbag_for_slot(act, act.slots[0]).fcurves
        assert all(len(fc.keyframe_points) == (1 if fc.data_path.endswith(".influence") else n) for fc in fcs)


def test_slotted_actions_on_new_blender(scene):
    obj = create_standard_armature()
    action = pose_keyframes.write_pose_keyframes(obj, synthetic_pose(5), action_name="x")
    if keyframes.SLOTTED_ACTIONS:
        assert obj.animation_data.action_slot is not None
        assert obj.animation_data.action_slot in list(action.slots)
        assert not hasattr(action, "fcurves") or bpy.app.version < (5, 0, 0)
    else:
        assert len(action.fcurves) == 83 + 4          # (+ the leg IK constraints' influence, keyed off)


def test_bad_pose_shape_is_rejected_before_anything_changes(scene, snapshot):
    obj = create_standard_armature()
    before = snapshot()
    with pytest.raises(ValueError):
        pose_keyframes.write_pose_keyframes(obj, np.zeros((10, 78)))
    assert snapshot() == before


def test_ik_constraints_on_keyed_bones_are_keyed_off_so_fk_drives_the_legs(scene):
    obj = create_standard_armature()
    for side in "左右":
        c = obj.pose.bones[side + "ひざ"].constraints.new("IK")
        c.target, c.subtarget, c.chain_count = obj, side + "足ＩＫ", 2
    pose = synthetic_pose(30, seed=11)
    action = pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1)
    paths = {fc.data_path for fc in keyframes.action_fcurves(action, obj)}
    assert 'pose.bones["左ひざ"].constraints["IK"].influence' in paths
    _check_joints(obj, pose, 1, [3, 20], 1e-5)
    # the constraint itself is untouched (the previous action would still use it)
    assert obj.pose.bones["左ひざ"].constraints["IK"].mute is False
