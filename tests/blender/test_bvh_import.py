# SPDX-License-Identifier: GPL-3.0-or-later
"""File > Import > Motion capture (.bvh): onto the active armature through its bone map, keys in a
new action (the previous one kept); bad input changes nothing; the shared takes against Blender's
own BVH importer (limb directions in the body frame, feet, centre)."""
import re
import sys
from pathlib import Path

import numpy as np
import pytest

import bpy

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "core"))          # bvh_builders
sys.path.insert(0, str(HERE.parent.parent))            # benchmarks.bvh_reference

from bvh_builders import small_bvh, write_capture  # noqa: E402
from machinedancing.blender import keyframes, operators  # noqa: E402
from machinedancing.blender.armature import create_standard_armature, mmd_to_blender_positions  # noqa: E402
from machinedancing.core.motion.bvh_retarget import load_capture  # noqa: E402
from machinedancing.core.motion.skeleton import STANDARD  # noqa: E402
from rigs import mixamo_tpose, world_directions  # noqa: E402
from test_vmd_io import BODY, _worst_joint_error  # noqa: E402  (VMD frame f = scene frame f + 1, as here)


@pytest.fixture
def capture_file(tmp_path):
    return write_capture(tmp_path / "salsa take.bvh", seed=4, frames=60)


def test_import_onto_a_new_standard_armature_plays_the_converted_capture(scene, capture_file):
    assert bpy.context.active_object is None
    assert bpy.ops.machinedancing.import_bvh(filepath=str(capture_file)) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "ARMATURE" and obj.animation_data.action.name == "salsa take"
    n = int(np.floor(59 / 60 * 30 + 1e-9)) + 1                          # the scene runs at 30 fps
    assert scene.frame_end >= n
    expected = mmd_to_blender_positions(STANDARD.joints_from_pose(load_capture(capture_file).poses_at(
        np.arange(n) / 30.0))[:, [STANDARD.index(b) for b in BODY]])
    assert _worst_joint_error(obj, expected, range(0, n, 3)) < 1e-3       # metres; capture frame 0 = frame 1


def test_import_with_plant_feet_plays_the_planted_capture(scene, capture_file):
    """Plant feet: the armature plays the capture's poses with the feet planted (the core's planting,
    keyed through the standard armature's leg IK), the lowest sole on the floor."""
    from machinedancing.core.motion import foot_contact, foot_planting

    assert bpy.ops.machinedancing.import_bvh(filepath=str(capture_file), plant_feet=True) == {"FINISHED"}
    obj = bpy.context.active_object
    n = int(np.floor(59 / 60 * 30 + 1e-9)) + 1
    planted = foot_planting.plant_feet(load_capture(capture_file).poses_at(np.arange(n) / 30.0), 30.0).pose
    joints = STANDARD.joints_from_pose(planted)
    heights = foot_contact.sole_heights(foot_contact.sole_points(joints))
    assert heights.min() >= -0.02 and heights.min(axis=1).max() <= 0.1
    expected = mmd_to_blender_positions(joints[:, [STANDARD.index(b) for b in BODY]])
    assert _worst_joint_error(obj, expected, range(0, n, 3)) < 1e-3
    paths = {fc.data_path for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}
    assert {'pose.bones["左足ＩＫ"].location', 'pose.bones["右つま先ＩＫ"].location'} <= paths
    assert obj.pose.bones["左ひざ"].constraints["IK"].influence == 1.0


def test_import_onto_a_tpose_rig_keeps_its_previous_action(scene, capture_file):
    rig = mixamo_tpose()
    old = bpy.data.actions.new("hand animation")
    rig.animation_data_create().action = old
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.machinedancing.import_bvh(filepath=str(capture_file)) == {"FINISHED"}
    ad = rig.animation_data
    assert ad.action.name == "salsa take" and ad.action != old
    assert old.use_fake_user and [t.name for t in ad.nla_tracks] == ["hand animation"] and ad.nla_tracks[0].mute
    assert len([o for o in bpy.data.objects if o.type == "ARMATURE"]) == 1   # no new armature
    # the rig's limbs point where the standard skeleton's do (world directions, as a VMD import does)
    capture = load_capture(capture_file)
    pose = capture.poses_at(np.array([10 / 30.0]))
    heads = mmd_to_blender_positions(STANDARD.joints_from_pose(pose)[0])
    scene.frame_set(11)
    for bone, (a, b) in {"mixamorig:LeftArm": ("左腕", "左ひじ"), "mixamorig:RightUpLeg": ("右足", "右ひざ"),
                         "mixamorig:LeftForeArm": ("左ひじ", "左手首")}.items():
        want = heads[STANDARD.index(b)] - heads[STANDARD.index(a)]
        got = world_directions(rig, [bone])[0]
        assert np.degrees(np.arccos(np.clip(np.dot(got, want / np.linalg.norm(want)), -1, 1))) < 0.5, bone


def _fails(match, snapshot, **kwargs):
    before = snapshot()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.machinedancing.import_bvh(**kwargs)
    message = str(info.value)
    assert "Traceback" not in message and "bug" not in message
    assert re.search(match, message), message
    assert snapshot() == before


def test_bad_input_leaves_the_scene_as_it_was(scene, tmp_path, snapshot, capture_file):
    create_standard_armature(with_mannequin=False)
    broken = tmp_path / "broken.bvh"
    broken.write_text(small_bvh(3)[:-30], encoding="utf-8")
    _fails(r"broken\.bvh.*complete frame", snapshot, filepath=str(broken))
    empty = tmp_path / "empty.bvh"
    empty.write_text("", encoding="utf-8")
    _fails(r"empty\.bvh: the file is empty", snapshot, filepath=str(empty))
    robot = _write(tmp_path / "robot.bvh", small_bvh(3))                  # two joints: no humanoid
    _fails(r"robot\.bvh: required bone\(s\) not found: .*Joint map", snapshot, filepath=str(robot))
    _fails(r"joint map file not found", snapshot, filepath=str(capture_file), joint_map=str(tmp_path / "none.toml"))
    _fails(r"is a folder", snapshot, filepath=str(tmp_path))
    tiny_step = _write(tmp_path / "tiny step.bvh", re.sub(r"Frame Time:.*", "Frame Time: 1e-320", small_bvh(3)))
    _fails(r"tiny step\.bvh, line \d+: 'Frame Time:' must be seconds per frame from 0\.0001 to 10", snapshot,
           filepath=str(tiny_step))      # was "MachineDancing failed (OverflowError ...); this is a bug"
    # an armature whose bones do not map
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.object.armature_add()
    _fails(r"no bone matches a humanoid", snapshot, filepath=str(capture_file))


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_the_file_import_menu_offers_motion_capture(scene):
    from types import SimpleNamespace

    from layout_recorder import RecordingLayout

    assert operators.menu_import_capture in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    layout = RecordingLayout()
    operators.menu_import_capture(SimpleNamespace(layout=layout), bpy.context)
    assert [(c["idname"], c.get("text")) for c in layout.calls("operator")] == [
        ("machinedancing.import_bvh", "Motion capture (.bvh) [MachineDancing]")]


# --------------------------------------------------------------------------- the shared takes

#: Takes measured here (all 28 in benchmarks/bench_bvh.py): a clean one, the longest, the follow of a
#: take with a dip (60_11's partner) and one whose head the converter's notes call wrong.
SHARED_TAKES = ("60_03", "61_09", "60_11", "60_06")


@pytest.mark.parametrize("take", SHARED_TAKES)
def test_shared_takes_agree_with_blenders_own_importer(shared_data, take, scene):
    from benchmarks.bvh_reference import LIMBS, compare_take

    path = shared_data / "mocap" / "cmu_salsa" / f"{take}_scaled.bvh"
    figures = compare_take(path)
    for limb in LIMBS:
        assert figures[f"{limb} median"] < 3.0 and figures[f"{limb} p95"] < 8.0, (limb, figures)
    assert figures["right axis angle max"] < 5.0                       # never mirrored or swapped
    assert figures["upper arm L closer to the other side (fraction)"] < 0.01
    assert figures["upper arm R closer to the other side (fraction)"] < 0.01
    assert figures["feet: largest per-second difference from the capture's lowest ankle (units)"] < 0.3
    assert figures["of them, ours within 0.3 units of the rest ankle height (fraction)"] == 1.0
    for axis in ("x", "y (depth)", "z (height)"):
        assert figures[f"centre: hips' midpoint vs root, correlation {axis}"] >= 0.95
