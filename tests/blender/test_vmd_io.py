# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD import reproduces the core's FK; bezier curves become F-curve handles; export round trips."""
import numpy as np
import pytest

import bpy

from machinedancing.blender import keyframes, mmd_fcurves, pose_keyframes, vmd_export, vmd_import
from machinedancing.blender.armature import create_standard_armature, mmd_to_blender_positions
from machinedancing.core.motion import bake, vmd_file
from machinedancing.core.motion.skeleton import POSE_BONES, STANDARD
from rigs import standard_with_rolls, world_heads
from vmds import write_test_vmd

#: Joints compared with the core's bake: the body (the centre's own joint and the IK bones are
#: not body joints: the pose anchors the centre on 下半身, which folds グルーブ's offset into it).
BODY = [n for n in STANDARD.names if "ＩＫ" not in n and n != "センター"]


def _baked_joints(path):
    motion = vmd_file.read_vmd(path)
    last = max(int(t.frames.max()) for t in motion.bone_tracks().values())
    baked = bake.bake_motion(motion, frames=np.arange(last + 1, dtype=float))
    return mmd_to_blender_positions(baked.joints[:, [STANDARD.index(n) for n in BODY]])


def _worst_joint_error(obj, expected, frames):
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(int(f) + 1)            # VMD frame f is Blender frame f + 1
        worst = max(worst, float(np.abs(world_heads(obj, BODY) - expected[f]).max()))
    return worst


KNEES = np.array(["ひざ" in n for n in BODY])


def _check_ik_import(obj, expected, frames, *, reached: bool = True):
    """An IK-keyed dance on the standard armature's leg IK: every joint but the knees within 1 mm of
    the bake; the knees within 12.5 mm where the leg does not reach its goal (MMD's knee keeps its
    0.5° bend, Blender's IK straightens it), and within 0.1 mm at most frames when the dance's legs
    mostly ``reached`` their goals (a hand-made dance's; the test dance's goals are mostly out of reach)."""
    errors = []
    for f in frames:
        bpy.context.scene.frame_set(int(f) + 1)
        errors.append(np.abs(world_heads(obj, BODY) - expected[f]).max(axis=-1))
    errors = np.array(errors)
    assert errors[:, ~KNEES].max() < 1e-3, errors[:, ~KNEES].max()
    knees = errors[:, KNEES]
    assert knees.max() < 1.25e-2 and (np.median(knees) < 1e-4 or not reached), (knees.max(), np.median(knees))


@pytest.fixture
def test_vmd(tmp_path):
    path = tmp_path / "test dance.vmd"
    write_test_vmd(path)
    return path


def test_import_reproduces_core_fk_on_a_new_standard_armature(scene, test_vmd):
    assert bpy.context.active_object is None
    assert bpy.ops.machinedancing.import_vmd(filepath=str(test_vmd)) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "ARMATURE" and obj.animation_data.action.name == "test dance"
    expected = _baked_joints(test_vmd)
    _check_ik_import(obj, expected, range(0, 121, 3), reached=False)     # metres
    # its legs through the standard armature's leg IK: the targets keyed, the IK on
    curves = {fc.data_path: fc for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}
    assert curves['pose.bones["左ひざ"].constraints["IK"].influence'].keyframe_points[0].co[1] == 1.0
    assert 'pose.bones["右足ＩＫ"].location' in curves


def test_import_onto_an_armature_with_other_rolls(scene, test_vmd):
    obj = standard_with_rolls()
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.machinedancing.import_vmd(filepath=str(test_vmd)) == {"FINISHED"}
    assert bpy.context.active_object == obj and len(bpy.data.objects) == 1
    assert _worst_joint_error(obj, _baked_joints(test_vmd), range(0, 121, 4)) < 1e-3


def test_wavefile_reproduces_core_fk(scene, shared_mmd):
    path = shared_mmd / "wavefile_v2.vmd"
    result = vmd_import.import_vmd(path)
    expected = _baked_joints(path)
    _check_ik_import(result.armature, expected, range(0, expected.shape[0], 23))
    rolled = standard_with_rolls()
    vmd_import.import_vmd(path, rolled)
    assert _worst_joint_error(rolled, expected, range(5, expected.shape[0], 97)) < 1e-3


def test_bezier_curves_become_free_handles(scene, tmp_path):
    """A bone keyed on its own (no fold) keeps its VMD keys, and its curves become free handles
    as mmd_tools makes them: x exactly, y corrected so that Blender's component-wise
    interpolation follows MMD's slerp (a small change for small turns)."""
    from machinedancing.core.motion import curves as mmd_curves
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.vmd import BoneTrack, VmdMotion
    from machinedancing.core.motion.vmd_file import write_vmd

    frames = np.array([0, 10, 25, 40])
    curves = np.broadcast_to(np.array([20, 20, 107, 107], dtype=np.uint8), (4, 4, 4)).copy()
    curves[1, 3] = (100, 10, 30, 120)
    curves[2, 3] = (64, 0, 64, 127)
    neck = BoneTrack.linear("首", frames, None,
                            quat.from_axis_angle(np.array([[0, 1, 0.2]] * 4), np.array([0.0, 0.15, -0.1, 0.1])))
    neck.interpolation = curves
    head = BoneTrack.linear("頭", frames, None,   # turns of 40-70 degrees between keys
                            quat.from_axis_angle(np.array([[1, 0.3, 0.2]] * 4), np.array([0.0, 0.7, -0.5, 0.7])))
    head.interpolation = curves.copy()
    path = tmp_path / "neck.vmd"
    write_vmd(VmdMotion.from_bone_tracks([neck, head], ik_enabled={"左足ＩＫ": False, "右足ＩＫ": False}), path)
    result = vmd_import.import_vmd(path)
    obj = result.armature
    fcs = {(fc.data_path, fc.array_index): fc for fc in keyframes.action_fcurves(result.action, obj)}
    rq = [fcs[(keyframes.rotation_path("首"), i)] for i in range(4)]
    for fc in rq:
        kp = fc.keyframe_points
        assert [k.co[0] for k in kp] == [1, 11, 26, 41]           # VMD frame f on Blender frame f + 1
        assert [k.interpolation for k in kp][:2] == ["BEZIER", "BEZIER"]
        assert all(k.handle_left_type == "FREE" and k.handle_right_type == "FREE" for k in kp)
        for (k0, k1, c) in ((kp[0], kp[1], (100, 10, 30, 120)), (kp[1], kp[2], (64, 0, 64, 127))):
            d = (k1.co - k0.co) / 127.0
            assert k0.handle_right[0] == pytest.approx(k0.co[0] + c[0] * d[0], abs=1e-4)
            assert k1.handle_left[0] == pytest.approx(k0.co[0] + c[2] * d[0], abs=1e-4)
            if abs(d[1]) > 1e-4:
                assert (k0.handle_right[1] - k0.co[1]) / d[1] == pytest.approx(c[1], abs=3.0)
                assert (k1.handle_left[1] - k0.co[1]) / d[1] == pytest.approx(c[3], abs=3.0)
    # Blender's F-curves play MMD's slerp within the import's tolerance (0.005°) at every frame, also
    # for the head's long turns, whose segments are halved (easing kept) where one bezier cannot follow
    from mathutils import Quaternion
    f = np.arange(0, 41, dtype=float)
    for track in (neck, head):
        bone = track.name
        fq = [fcs[(keyframes.rotation_path(bone), i)] for i in range(4)]
        _, mmd = mmd_curves.sample_track(track, f)
        rest = obj.data.bones[bone].matrix_local.to_quaternion()
        for i, frame in enumerate(f):
            q = Quaternion([fc.evaluate(frame + 1) for fc in fq]).normalized()
            world = rest @ q @ rest.inverted()         # the bone's turn in Blender's frame
            x, y, z, w = mmd[i]
            expected = Quaternion((w, -x, -z, -y))     # MMD (x, y, z) -> Blender (x, z, y), a reflection
            sign = 1.0 if world.dot(expected) >= 0 else -1.0
            chord = np.linalg.norm(np.array(world) - sign * np.array(expected))
            angle = np.degrees(4.0 * np.arcsin(min(1.0, chord / 2.0)))   # accurate for float32 values
            assert angle <= mmd_fcurves.ROTATION_TOLERANCE_DEG * 1.01, (bone, frame, angle)
    head_keys = [k.co[0] for k in fcs[(keyframes.rotation_path("頭"), 0)].keyframe_points]
    assert {1, 11, 26, 41} <= set(head_keys) and len(head_keys) < 20   # split, not a key per frame
    # a bone without keys gets one key
    assert len(fcs[(keyframes.rotation_path("左ひじ"), 0)].keyframe_points) == 1


def _basis_quaternions(obj, frames):
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        out.append([tuple(obj.pose.bones[b].rotation_quaternion) for b in POSE_BONES])
    return np.array(out)


def _round_trip(path, tmp_path, frames):
    first = vmd_import.import_vmd(path, create_standard_armature(with_mannequin=False))
    out = tmp_path / "exported.vmd"
    info = vmd_export.export_vmd(first.armature, out)
    motion = vmd_file.read_vmd(out)
    # a dance whose legs MMD's IK plays (as hand-made dances key them) imports onto the standard
    # armature's leg IK, and exports so: the IK bones keyed, IK on
    assert motion.ik_enabled("左足ＩＫ", [0.0])[0] and vmd_file.read_vmd(path).ik_enabled("左足ＩＫ", [0.0])[0]
    assert set(motion.bone_names()) == set(POSE_BONES) | {"左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"}
    second = vmd_import.import_vmd(out, create_standard_armature(with_mannequin=False))
    a = _basis_quaternions(first.armature, frames)
    b = _basis_quaternions(second.armature, frames)
    # the pose is the normalised rotation (Blender normalises; bezier components need not be unit)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    a = a * np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    err = np.abs(a - b).max(axis=(0, 2))
    # the legs are what MMD's IK makes of the exported file, starting from the legs it solved before:
    # the same feet, the chain a little further along its swivel (WAVEFILE: 4.7e-4, 0.05°)
    legs = np.array([any(k in b for k in ("足", "ひざ")) for b in POSE_BONES])
    assert err[legs].max() < 1e-3, err[legs].max()
    return err[~legs].max(), info


def test_export_import_round_trip_keeps_the_pose(scene, test_vmd, tmp_path):
    err, info = _round_trip(test_vmd, tmp_path, range(1, 122))
    assert err < 1e-4, err
    assert info["frames"] == (0, 120)


def test_wavefile_round_trip(scene, shared_mmd, tmp_path):
    err, info = _round_trip(shared_mmd / "wavefile_v2.vmd", tmp_path, range(1, 2811, 4))
    assert err < 1e-4, err


def test_export_of_a_keyed_pose_sequence_plays_back_the_pose_in_the_core(scene, tmp_path):
    from dances import synthetic_pose

    obj = create_standard_armature()
    pose = synthetic_pose(60, seed=8)
    pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1)
    out = tmp_path / "dance.vmd"
    vmd_export.export_vmd(obj, out, reduce_keys=False)     # keyed every frame, kept so: exact
    baked = bake.bake_motion(vmd_file.read_vmd(out), frames=np.arange(60.0))
    joints = STANDARD.joints_from_pose(pose)
    idx = [STANDARD.index(n) for n in BODY]
    assert np.abs(baked.joints[:, idx] - joints[:, idx]).max() * 0.08 < 1e-4   # 0.1 mm


def test_vectorised_fcurve_evaluation_matches_blender(scene):
    """evaluate_fcurve (used by export) agrees with FCurve.evaluate on every kind of segment."""
    rng = np.random.default_rng(4)
    obj = create_standard_armature(with_mannequin=False)
    frames = np.cumsum(rng.integers(1, 9, size=40)).astype(float)
    kinds = ["LINEAR", "BEZIER", "CONSTANT", "SINE", "BEZIER", "BACK"]
    curves = []
    for i in range(6):
        values = rng.normal(size=40)
        interp = np.array([keyframes.INTERPOLATION[kinds[(i + j) % len(kinds)]] for j in range(40)])
        if i % 2:   # free handles, some reaching outside their segment (Blender corrects those)
            hl = np.stack([frames - rng.uniform(0.1, 6.0, 40), values + rng.normal(size=40)], -1)
            hr = np.stack([frames + rng.uniform(0.1, 6.0, 40), values + rng.normal(size=40)], -1)
            curves.append(keyframes.FCurveKeys(keyframes.location_path("センター"), i // 2, "センター", frames,
                                               values, interp, hl, hr))
        else:       # automatic handles
            curves.append(keyframes.FCurveKeys(keyframes.rotation_path("頭"), i // 2, "頭", frames, values,
                                               interp))
    action = keyframes.write_action(obj, "mixed", curves)
    probe = np.arange(frames[0] - 5, frames[-1] + 5, 0.5)
    for fc in keyframes.action_fcurves(action, obj):
        ours = vmd_export.evaluate_fcurve(fc, probe)
        theirs = np.array([fc.evaluate(f) for f in probe])
        np.testing.assert_allclose(ours, theirs, atol=2e-5)


def test_export_from_a_tpose_mixamo_rig_gives_back_the_mmd_pose(scene, tmp_path):
    """Retargeting is invertible: pose -> Mixamo T-pose rig (other rolls, no centre bone) -> VMD -> pose."""
    from dances import synthetic_pose
    from machinedancing.core.motion import quat
    from rigs import mixamo_tpose

    rig = mixamo_tpose()
    pose = synthetic_pose(45, seed=12)
    pose_keyframes.write_pose_keyframes(rig, pose, frame_start=1)
    out = tmp_path / "from mixamo.vmd"
    vmd_export.export_vmd(rig, out, reduce_keys=False)
    baked = bake.bake_motion(vmd_file.read_vmd(out), frames=np.arange(45.0))
    got = np.asarray(baked.pose, dtype=float)
    np.testing.assert_allclose(got[:, :3], pose[:, :3], atol=1e-3)          # centre, MMD units
    for k in range(19):
        a, b = got[:, 3 + 4 * k:7 + 4 * k], pose[:, 3 + 4 * k:7 + 4 * k]
        assert np.abs(quat.align_to(a, b) - b).max() < 1e-4, k


def test_import_with_the_mannequin_active_goes_onto_its_armature(scene, test_vmd):
    obj = create_standard_armature()
    mannequin = obj.children[0]
    bpy.context.view_layer.objects.active = mannequin
    assert bpy.ops.machinedancing.import_vmd(filepath=str(test_vmd)) == {"FINISHED"}
    assert len([o for o in bpy.data.objects if o.type == "ARMATURE"]) == 1
    assert obj.animation_data.action.name == "test dance"


def test_a_failed_import_leaves_rotation_modes_and_actions_as_they_were(scene, test_vmd, snapshot, monkeypatch):
    obj = create_standard_armature()
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.machinedancing.import_vmd(filepath=str(test_vmd)) == {"FINISHED"}     # an action to keep
    for name, mode in (("左腕", "XYZ"), ("右ひざ", "ZXY"), ("センター", "AXIS_ANGLE")):
        obj.pose.bones[name].rotation_mode = mode
    before = snapshot()

    def fail(fcurve, keys):
        raise RuntimeError("forced failure while writing keys")

    monkeypatch.setattr(keyframes, "write_keys", fail)
    with pytest.raises(RuntimeError, match="forced failure"):
        bpy.ops.machinedancing.import_vmd(filepath=str(test_vmd))
    assert snapshot() == before
    assert obj.pose.bones["右ひざ"].rotation_mode == "ZXY"
    assert obj.animation_data.action.name == test_vmd.stem
