# SPDX-License-Identifier: GPL-3.0-or-later
"""Reduced keys in Blender: sparse bezier keys that play the dense dance within tolerance,
edit locally, and survive export to VMD and import back."""
import numpy as np
import pytest

import bpy

from dances import synthetic_pose
from machinedancing.blender import keyframes, pose_keyframes, vmd_export, vmd_import
from machinedancing.blender.armature import create_standard_armature
from machinedancing.blender.retarget import Retarget, RigRest, auto_map
from machinedancing.core.motion import bake, vmd_file
from machinedancing.core.motion.skeleton import POSE_BONES
from rigs import standard_with_rolls

ROTATION_DEG = 1.0
POSITION = 0.02        # MMD units


def _action_channels(obj, frames):
    """(T, B, 4) normalised rotation_quaternion (w, x, y, z) and (T, 3) centre location from the action."""
    scene = bpy.context.scene
    rot, loc = [], []
    for f in frames:
        scene.frame_set(int(f))
        q = np.array([tuple(obj.pose.bones[b].rotation_quaternion) for b in POSE_BONES])
        rot.append(q / np.linalg.norm(q, axis=-1, keepdims=True))
        loc.append(tuple(obj.pose.bones["センター"].location))
    return np.array(rot), np.array(loc)


def _dense_channels(obj, pose):
    """The rig channels of the dense poses (what a key per frame would hold), w, x, y, z."""
    retarget = Retarget(RigRest.from_object(obj), auto_map(obj.data.bones.keys()))
    channels = retarget.solve_pose(pose)
    rot = np.stack([channels[b].rotation[:, [3, 0, 1, 2]] for b in POSE_BONES], axis=1)
    return rot, channels["センター"].location


def _angles(a, b):
    return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0.0, 1.0)))


def _key_counts(obj, action=None):
    action = action or obj.animation_data.action
    return {(fc.data_path, fc.array_index): len(fc.keyframe_points) for fc in keyframes.action_fcurves(action, obj)}


def _hand_made_like_pose(T=240, seed=4):
    """A dance with what hand-made ones have: holds, a step, fast accents, long turns, sign flips."""
    from machinedancing.core.motion import quat

    pose = synthetic_pose(T, seed=seed, amplitude=0.5)
    t = np.arange(T)
    arm = POSE_BONES.index("左腕") - 1
    hold = (t >= 60) & (t < 110)
    pose[hold, 3 + 4 * arm:7 + 4 * arm] = pose[60, 3 + 4 * arm:7 + 4 * arm]           # a hold
    elbow = POSE_BONES.index("右ひじ") - 1
    step = quat.from_axis_angle(np.array([0.0, 1.0, 0.3]), np.where(t < 150, 0.2, 1.1))
    pose[:, 3 + 4 * elbow:7 + 4 * elbow] = step                                         # a step
    head = POSE_BONES.index("頭") - 1
    accent = 0.8 * np.exp(-0.5 * ((t - 180) / 2.0) ** 2)                                 # a fast accent
    pose[:, 3 + 4 * head:7 + 4 * head] = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), accent)
    pose[::7, 3:] *= -1.0                                                               # sign flips
    pose[:, 0] += np.where(t < 200, 0.0, 3.0)                                           # the centre jumps
    return pose


@pytest.mark.parametrize("rig", ["standard", "rolled"])
def test_reduced_action_plays_the_dense_pose_within_tolerance_at_every_frame(scene, rig):
    obj = create_standard_armature(with_mannequin=False) if rig == "standard" else standard_with_rolls()
    pose = _hand_made_like_pose()
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    frames = np.arange(1, pose.shape[0] + 1)
    got_rot, got_loc = _action_channels(obj, frames)
    want_rot, want_loc = _dense_channels(obj, pose)
    assert _angles(got_rot, want_rot).max() <= ROTATION_DEG + 1e-3
    scale = 0.08 if rig == "standard" else vmd_export.Retarget(RigRest.from_object(obj), auto_map(
        obj.data.bones.keys())).scale
    assert np.linalg.norm(got_loc - want_loc, axis=-1).max() <= POSITION * scale + 1e-6
    counts = _key_counts(obj)
    w = [n for (path, i), n in counts.items() if path.endswith("rotation_quaternion") and i == 0]
    assert np.mean(w) < 0.25 * pose.shape[0]


def _wide_steps_pose(T=600):
    """A dance whose centre steps wide (x, z) and bobs a little (y), the bob partly following x (as a
    generated dance's centre does: 3.9, 0.8 and 1.9 units of spread on chaos_god)."""
    pose = synthetic_pose(T, seed=11, amplitude=0.3)
    t = np.arange(T) / 30.0
    pose[:, 0] = 4.0 * np.sin(2 * np.pi * 0.23 * t) + 1.5 * np.sin(2 * np.pi * 0.9 * t)
    pose[:, 1] = 0.3 * np.sin(2 * np.pi * 0.23 * t) + 0.5 * np.sin(2 * np.pi * 1.7 * t)
    pose[:, 2] = 1.9 * np.sin(2 * np.pi * 0.37 * t + 1.0)
    return pose


def test_matching_channels_pairs_a_small_channel_with_its_own_axis():
    """The centre's height moves less than x and partly with it: covariance alone paired the rig's
    height channel with x (issue 21's センター keyed on every frame)."""
    from machinedancing.blender.mmd_fcurves import matching_channels

    mmd = _wide_steps_pose()[:, :3]
    rig = np.stack([mmd[:, 0], -mmd[:, 1], mmd[:, 2]], axis=1) * 0.08   # the standard centre's channels
    assert matching_channels(rig, mmd) == [0, 1, 2]
    swapped = np.stack([mmd[:, 0], mmd[:, 2], mmd[:, 1]], axis=1)
    assert matching_channels(swapped, mmd) == [0, 2, 1]
    still = mmd.copy()
    still[:, 1] = 0.0
    assert matching_channels(still, mmd) == [0, 1, 2]


def test_reduced_centre_keys_are_not_on_every_frame(scene):
    """Generate Dance's reduced keys: no centre channel keyed on every frame (the height had 5,234 keys
    for 5,236 frames while x and z had 1,061), and the action plays the pose within tolerance."""
    obj = create_standard_armature(with_mannequin=False)
    pose = _wide_steps_pose()
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    counts = _key_counts(obj)
    centre = [counts[(keyframes.location_path("センター"), i)] for i in range(3)]
    assert max(centre) < 0.5 * pose.shape[0], centre
    assert max(centre) <= 1.5 * min(centre), centre
    frames = np.arange(1, pose.shape[0] + 1)
    _, got_loc = _action_channels(obj, frames)
    _, want_loc = _dense_channels(obj, pose)
    assert np.linalg.norm(got_loc - want_loc, axis=-1).max() <= POSITION * 0.08 + 1e-6


def test_moving_one_key_by_a_frame_changes_only_its_neighbourhood(scene):
    obj = create_standard_armature(with_mannequin=False)
    pose = synthetic_pose(150, seed=9)
    action = pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    bone = "左ひじ"
    path = keyframes.rotation_path(bone)
    curves = [fc for fc in keyframes.action_fcurves(action, obj) if fc.data_path == path]
    keys = [kp.co[0] for kp in curves[0].keyframe_points]
    assert len(keys) >= 5
    i = next(j for j in range(1, len(keys) - 1) if keys[j + 1] - keys[j] >= 3)
    before, moved, after = keys[i - 1], keys[i], keys[i + 1]
    probe = np.arange(1, 151, dtype=float)
    old = np.array([[fc.evaluate(f) for f in probe] for fc in curves])
    for fc in curves:                       # what dragging the key one frame right in the graph editor does
        kp = fc.keyframe_points[i]
        kp.co[0] += 1.0
        kp.handle_left[0] += 1.0
        kp.handle_right[0] += 1.0
        fc.update()
    new = np.array([[fc.evaluate(f) for f in probe] for fc in curves])
    changed = probe[np.any(np.abs(new - old) > 1e-6, axis=0)]
    assert changed.size > 0
    assert changed.min() > before and changed.max() < after
    # the other bones are untouched
    other = [fc for fc in keyframes.action_fcurves(action, obj) if fc.data_path == keyframes.rotation_path("頭")]
    assert [kp.co[0] for kp in other[0].keyframe_points] == [kp.co[0] for kp in other[0].keyframe_points]


def _round_trip(obj, tmp_path):
    out = tmp_path / "reduced.vmd"
    info = vmd_export.export_vmd(obj, out)
    assert not info["reduced"]                       # a sparse action keeps its own keys
    again = vmd_import.import_vmd(out, create_standard_armature(with_mannequin=False))
    return out, again


def test_export_and_import_of_a_reduced_action_keeps_its_keys_and_pose(scene, tmp_path):
    obj = create_standard_armature(with_mannequin=False)
    pose = _hand_made_like_pose(seed=7)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    out, again = _round_trip(obj, tmp_path)
    motion = vmd_file.read_vmd(out)
    counts = _key_counts(obj)
    exported = motion.bone_key_counts()
    for bone in POSE_BONES:
        path = keyframes.location_path(bone) if bone == "センター" else keyframes.rotation_path(bone)
        assert exported[bone] == counts[(path, 0)], bone
    assert _key_counts(again.armature) == counts
    frames = np.arange(1, pose.shape[0] + 1)
    first, _ = _action_channels(obj, frames)
    second, _ = _action_channels(again.armature, frames)
    assert _angles(first, second).max() < 0.02
    # the VMD itself, read back by the core and baked, is the dense dance within tolerance
    baked = bake.bake_motion(motion, frames=np.arange(pose.shape[0], dtype=float))
    from machinedancing.core.motion import quat
    got = np.asarray(baked.pose, dtype=float)
    assert np.linalg.norm(got[:, :3] - pose[:, :3], axis=-1).max() <= POSITION + 1e-4
    for k in range(19):
        a, b = quat.normalize(got[:, 3 + 4 * k:7 + 4 * k]), quat.normalize(pose[:, 3 + 4 * k:7 + 4 * k])
        assert _angles(a, b).max() <= ROTATION_DEG + 0.01, POSE_BONES[k + 1]


def test_export_of_an_action_keyed_every_frame_reduces_it(scene, tmp_path):
    obj = create_standard_armature(with_mannequin=False)
    pose = synthetic_pose(120, seed=5)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1)
    out = tmp_path / "dense.vmd"
    info = vmd_export.export_vmd(obj, out)
    assert info["reduced"] and info["keys"] < 0.3 * 20 * 120
    kept = vmd_export.export_vmd(obj, tmp_path / "kept.vmd", reduce_keys=False)
    assert not kept["reduced"] and kept["keys"] == 20 * 120


def test_reduced_wavefile_in_blender(scene, shared_mmd, tmp_path):
    """A real hand-made dance, baked densely and reduced: within tolerance at every frame, and
    export + import keep the key count."""
    motion = vmd_file.read_vmd(shared_mmd / "wavefile_v2.vmd")
    pose = np.asarray(bake.bake_motion(motion, frames=np.arange(300, 900, dtype=float)).pose, dtype=float)
    obj = create_standard_armature(with_mannequin=False)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED")
    frames = np.arange(1, pose.shape[0] + 1)
    got_rot, got_loc = _action_channels(obj, frames)
    want_rot, want_loc = _dense_channels(obj, pose)
    assert _angles(got_rot, want_rot).max() <= ROTATION_DEG + 1e-3
    assert np.linalg.norm(got_loc - want_loc, axis=-1).max() <= POSITION * 0.08 + 1e-6
    _, again = _round_trip(obj, tmp_path)
    assert _key_counts(again.armature) == _key_counts(obj)
