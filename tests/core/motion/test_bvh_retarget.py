# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH captures built in test code convert to the standard-skeleton rotations they were built from."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bvh_builders import (ORDERS, POSER_NAMES, build_skeleton, capture_bvh, mirror_positions,
                          mirror_quaternions, smooth_pose)
from machinedancing.core.motion import quat
from machinedancing.core.motion.bone_map import BoneMappingError
from machinedancing.core.motion.bvh import parse_bvh
from machinedancing.core.motion.bvh_retarget import CaptureRetarget, map_capture_joints
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

T = 90
LIMB_CHILD = {"左肩": "左腕", "左腕": "左ひじ", "左ひじ": "左手首", "右肩": "右腕", "右腕": "右ひじ", "右ひじ": "右手首",
              "左足": "左ひざ", "左ひざ": "左足首", "右足": "右ひざ", "右ひざ": "右足首", "首": "頭"}


def _convert(text: str) -> tuple[CaptureRetarget, np.ndarray]:
    motion = parse_bvh(text, "built.bvh")
    capture = CaptureRetarget(motion, map_capture_joints(motion))
    return capture, capture.poses_at(np.arange(motion.num_frames) * motion.frame_time)


def _rotation_error_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(quat.angle_between(a, b)).max())


def _expected_lift(pose: np.ndarray) -> float:
    """The floor rule: the 1st percentile of each frame's lower ankle goes to the rest ankle height."""
    joints = STANDARD.joints_from_pose(pose)
    ankles = [STANDARD.index("左足首"), STANDARD.index("右足首")]
    return float(STANDARD.rest_heads[ankles[0], 1] - np.percentile(joints[:, ankles, 1].min(axis=1), 1.0))


@pytest.mark.parametrize("seed", range(6))
def test_standard_hierarchy_capture_gives_back_its_pose_in_every_channel_order(seed):
    """The standard hierarchy as a BVH (metres, right-handed, a non-zero root offset, each joint
    in one of the six Euler orders, the root's rotations before or after its positions):
    the converter returns the very 79-d pose it was built from."""
    known = smooth_pose(T, seed=seed)
    skel = build_skeleton("mmd", "A", seed=seed, root_offset=(0.31, -0.2, 0.45), root_rotation_first=seed % 2 == 1)
    assert {skel.orders[j] for j in range(len(skel.orders))} == set(ORDERS)   # every order is used
    text, _ = capture_bvh(skel, known)
    capture, pose = _convert(text)
    assert capture.scale == pytest.approx(1 / 0.08)
    for k, name in enumerate(POSE_ROTATION_BONES):
        cols = pose_rotation_slice(k)
        assert _rotation_error_deg(pose[:, cols], known[:, cols]) < 1e-5, name
    expected_centre = known[:, :3] + np.array([0.0, _expected_lift(known), 0.0])
    np.testing.assert_allclose(pose[:, :3], expected_centre, atol=1e-6)


def _world_directions(pose: np.ndarray) -> dict:
    """Unit world direction (T, 3) of each limb (joint -> child joint) of standard poses."""
    heads, world = STANDARD.forward_kinematics(*STANDARD.pose_to_local(pose))
    out = {}
    for role, child in LIMB_CHILD.items():
        d = heads[:, STANDARD.index(child)] - heads[:, STANDARD.index(role)]
        out[role] = d / np.linalg.norm(d, axis=1, keepdims=True)
    return out


def _capture_directions(skel, motion) -> dict:
    """The same limbs of the capture (its own joints), in MMD axes."""
    index = {r: i for i, r in enumerate(skel.roles)}
    p = mirror_positions(motion["world_pos"])
    out = {}
    for role, child in LIMB_CHILD.items():
        d = p[:, index[child]] - p[:, index[role]]
        out[role] = d / np.linalg.norm(d, axis=1, keepdims=True)
    return out


@pytest.mark.parametrize("rest", ["A", "T"])
def test_poser_capture_limbs_point_where_the_capture_points_and_twist_with_it(rest):
    """Poser names (the shared takes' naming), an A-pose or a T-pose rest: every limb of the
    converted pose points along the capture's joint -> joint line, and turns about it with
    the capture's joint (its rotation relative to the joint's is the same on every frame)."""
    known = smooth_pose(T, seed=3)
    skel = build_skeleton("poser", rest, seed=3, root_offset=(0.0, 0.9, 0.0))
    text, motion = capture_bvh(skel, known)
    capture, pose = _convert(text)
    assert capture.bone_map.family == "poser"
    ours, theirs = _world_directions(pose), _capture_directions(skel, motion)
    for role in LIMB_CHILD:
        err = np.degrees(np.arccos(np.clip(np.sum(ours[role] * theirs[role], axis=1), -1, 1)))
        assert err.max() < 1e-4, (role, err.max())
    _, world = STANDARD.forward_kinematics(*STANDARD.pose_to_local(pose))
    index = {r: i for i, r in enumerate(skel.roles)}
    for role in ("左肩", "左腕", "左ひじ", "左手首", "右腕", "右ひじ", "左足", "左ひざ", "左足首", "右足首", "首", "頭"):
        g = mirror_quaternions(motion["world_rot"][:, index[role]])
        relative = quat.multiply(quat.conjugate(g), world[:, STANDARD.index(role)])
        assert _rotation_error_deg(relative, np.broadcast_to(relative[0], relative.shape)) < 1e-4, role


def test_tpose_and_apose_captures_of_one_motion_convert_to_one_dance():
    """The same world motion captured on a T-pose rest and on an A-pose rest: the same limb
    directions, and the same rotations for every bone whose rest the two share."""
    known = smooth_pose(T, seed=5)
    poses = {}
    for rest in ("A", "T"):
        text, _ = capture_bvh(build_skeleton("poser", rest, seed=5), known)
        poses[rest] = _convert(text)[1]
    a, t = _world_directions(poses["A"]), _world_directions(poses["T"])
    for role in LIMB_CHILD:
        assert np.degrees(np.arccos(np.clip(np.sum(a[role] * t[role], axis=1), -1, 1))).max() < 1e-4, role
    for k, name in enumerate(POSE_ROTATION_BONES):
        if name[1:] in ("肩", "腕", "ひじ", "手首"):
            continue   # the arm chains' rests differ (their roll about the bone follows each rest)
        cols = pose_rotation_slice(k)
        assert _rotation_error_deg(poses["A"][:, cols], poses["T"][:, cols]) < 1e-4, name
    np.testing.assert_allclose(poses["A"][:, :3], poses["T"][:, :3], atol=1e-6)


def test_tpose_rest_frame_has_horizontal_arms_raised_by_the_shortest_arc():
    """Every channel at zero on a T-pose capture: the standard arms are lifted from their
    A-pose rest to horizontal by the shortest rotation (a known rotation), legs and torso at rest."""
    rest_pose = np.zeros((4, 79))
    rest_pose[:, 6::4] = 1.0
    skel = build_skeleton("poser", "T")
    zero_text, _ = capture_bvh(skel, rest_pose)
    zero_text = zero_text.split("MOTION")[0] + "MOTION\nFrames: 2\nFrame Time: 0.0333333\n" + \
        "\n".join(" ".join(["0"] * (6 + 3 * (len(skel.names) - 1))) for _ in range(2)) + "\n"
    _, pose = _convert(zero_text)
    heads, world = STANDARD.forward_kinematics(*STANDARD.pose_to_local(pose))
    index = {r: i for i, r in enumerate(skel.roles)}
    for side in "左右":
        arm, elbow = STANDARD.index(side + "腕"), STANDARD.index(side + "ひじ")
        d = heads[0, elbow] - heads[0, arm]
        capture_rest = mirror_positions(skel.offsets[index[side + "ひじ"]])   # the capture's arm at rest
        assert abs(capture_rest[1]) < 1e-9                                     # ... is horizontal
        np.testing.assert_allclose(d / np.linalg.norm(d), capture_rest / np.linalg.norm(capture_rest), atol=1e-6)
        rest_dir = STANDARD.rest_heads[elbow] - STANDARD.rest_heads[arm]
        assert _rotation_error_deg(world[0, arm], quat.rotation_between(rest_dir, capture_rest)) < 1e-5
    for name in ("下半身", "上半身", "首", "頭", "左足", "左ひざ", "右足首"):
        k = POSE_ROTATION_BONES.index(name)
        assert np.degrees(quat.angle(pose[0, pose_rotation_slice(k)])) < 1e-5, name


def test_a_z_up_capture_facing_minus_y_converts_as_the_y_up_one():
    """A capture stored Z-up facing -Y (as Blender's BVH exporter writes an armature) gives the
    same dance: the axis-aligned body rotation finds its up and its front."""
    known = smooth_pose(T, seed=8)
    skel = build_skeleton("poser", "A", seed=8)
    text_y, motion = capture_bvh(skel, known)
    turn = Rotation.from_euler("x", 90, degrees=True)       # BVH Y up -> Z up (+Z front -> -Y front)
    skel_z = build_skeleton("poser", "A", seed=8)
    skel_z.offsets = turn.apply(skel.offsets)
    skel_z.end_sites = [None if e is None else turn.apply(e) for e in skel.end_sites]
    from bvh_builders import bvh_text

    values = motion["values"].copy()
    values[:, :3] = turn.apply(values[:, :3])                # the root's position (channels first)
    column = 3
    for j, order in enumerate(skel.orders):                  # every joint turns the same: L -> turn L turn⁻¹
        local = Rotation.from_euler(order, values[:, column:column + 3], degrees=True)
        values[:, column:column + 3] = (turn * local * turn.inv()).as_euler(order, degrees=True)
        column += 3
    text_z = bvh_text(skel.names, skel.parents, skel_z.offsets, motion["channels"], skel_z.end_sites, values, 1 / 30)
    _, pose_y = _convert(text_y)
    _, pose_z = _convert(text_z)
    for k, name in enumerate(POSE_ROTATION_BONES):
        cols = pose_rotation_slice(k)
        assert _rotation_error_deg(pose_y[:, cols], pose_z[:, cols]) < 1e-4, name
    np.testing.assert_allclose(pose_y[:, :3], pose_z[:, :3], atol=1e-5)


def test_a_spine_joint_between_mapped_ones_does_not_bend_the_standard_bone_off_the_line():
    """An unmapped joint inside a limb (CMU's upperneck, Mixamo's Spine1): the standard bone still
    points exactly along the line from its joint to the next mapped joint."""
    known = smooth_pose(T, seed=11)
    skel = build_skeleton("poser", "A", seed=11)
    text, motion = capture_bvh(skel, known)
    # rename lForeArm's parent chain: insert nothing, but map the elbow onto the hand joint
    # through a joint map, so lShldr -> lHand skips lForeArm
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "map.toml"
        path.write_text('[bones]\n"elbow.L" = "lHand"\n"wrist.L" = ""\n', encoding="utf-8")
        m = parse_bvh(text, "built.bvh")
        capture = CaptureRetarget(m, map_capture_joints(m, path))
    pose = capture.poses_at(np.arange(m.num_frames) * m.frame_time)
    heads, _ = STANDARD.forward_kinematics(*STANDARD.pose_to_local(pose))
    index = {r: i for i, r in enumerate(skel.roles)}
    p = mirror_positions(motion["world_pos"])
    theirs = p[:, index["左手首"]] - p[:, index["左腕"]]
    ours = heads[:, STANDARD.index("左ひじ")] - heads[:, STANDARD.index("左腕")]
    cos = np.sum(theirs * ours, axis=1) / np.linalg.norm(theirs, axis=1) / np.linalg.norm(ours, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1e-4


def test_joint_names_of_the_common_exporters_map():
    poser = list(POSER_NAMES.values())
    assert map_capture_joints(parse_bvh(_named(poser))).family == "poser"
    cmu = ["root", "lhipjoint", "lfemur", "ltibia", "lfoot", "rhipjoint", "rfemur", "rtibia", "rfoot", "lowerback",
           "upperback", "thorax", "lowerneck", "upperneck", "head", "lclavicle", "lhumerus", "lradius", "lwrist",
           "rclavicle", "rhumerus", "rradius", "rwrist"]
    m = map_capture_joints(parse_bvh(_named(cmu)))
    assert m.family == "cmu_asf" and m.bones["左ひじ"] == "lradius" and m.bones["上半身2"] == "thorax"
    rokoko = ["Hips", "Spine1", "Spine2", "Spine3", "Spine4", "Neck", "Head"] + [
        f"{s}{b}" for s in ("Left", "Right") for b in ("Shoulder", "Arm", "ForeArm", "Hand", "Thigh", "Shin", "Foot")]
    m = map_capture_joints(parse_bvh(_named(rokoko)))
    assert m.family == "rokoko" and m.bones["左足"] == "LeftThigh" and m.bones["上半身"] == "Spine1"
    mixamo = [f"mixamorig:{n}" for n in ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"] + [
        f"{s}{b}" for s in ("Left", "Right") for b in ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot")]]
    m = map_capture_joints(parse_bvh(_named(mixamo)))
    assert m.family == "mixamo" and m.bones["左ひざ"] == "mixamorig:LeftLeg"
    metarig = ["spine", "spine.001", "spine.002", "spine.003", "spine.004", "spine.005", "spine.006"] + [
        f"{b}.{s}" for s in "LR" for b in ("shoulder", "upper_arm", "forearm", "hand", "thigh", "shin", "foot")]
    m = map_capture_joints(parse_bvh(_named(metarig)))
    assert m.family == "metarig" and m.bones["下半身"] == "spine" and m.bones["頭"] == "spine.006"


def _named(names: list) -> str:
    """A one-frame BVH chain of the given joint names (geometry irrelevant for the naming)."""
    from bvh_builders import bvh_text

    n = len(names)
    channels = [["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]] + \
        [["Zrotation", "Xrotation", "Yrotation"]] * (n - 1)
    return bvh_text(names, np.arange(n) - 1, np.tile([0.0, 0.1, 0.0], (n, 1)), channels, [None] * n,
                    np.zeros((1, 6 + 3 * (n - 1))), 1 / 30)


def test_unmappable_joints_and_bad_maps_name_the_fix(tmp_path):
    with pytest.raises(BoneMappingError, match=r"built\.bvh: no bone matches .*--map MAP\.toml"):
        map_capture_joints(parse_bvh(_named(["a", "b", "c"]), "built.bvh"))
    with pytest.raises(BoneMappingError, match=r"required bone\(s\) not found: .*左ひざ .*--map"):
        map_capture_joints(parse_bvh(_named([n for n in POSER_NAMES.values() if n != "lShin"]), "built.bvh"))
    path = tmp_path / "map.toml"
    path.write_text('[bones]\n"knee.L" = "LShinn"\n', encoding="utf-8")
    with pytest.raises(BoneMappingError, match=r"map\.toml: \[bones\] gives 'LShinn' for 左ひざ but there is no joint"):
        map_capture_joints(parse_bvh(_named(list(POSER_NAMES.values()))), path)
    path.write_text('[bones]\nknee = "lShin"\n', encoding="utf-8")
    with pytest.raises(BoneMappingError, match=r"unknown role 'knee'"):
        map_capture_joints(parse_bvh(_named(list(POSER_NAMES.values()))), path)
    # a map that puts the elbow above the arm
    path.write_text('[bones]\n"elbow.L" = "lCollar"\n"shoulder.L" = ""\n', encoding="utf-8")
    skel = build_skeleton("poser", "A")
    text, _ = capture_bvh(skel, smooth_pose(4))
    m = parse_bvh(text, "built.bvh")
    with pytest.raises(BoneMappingError, match=r"'lCollar' \(左ひじ\) is not below 'lShldr' \(左腕\)"):
        CaptureRetarget(m, map_capture_joints(m, path))


def test_the_lower_foot_stays_near_the_captures_and_the_hips_on_its_path_whatever_the_leg_proportions():
    """A capture with a short thigh and a long shin (unlike the standard leg): the hips follow the
    capture's (scaled) path with one height offset, except where the lower standard ankle would be
    more than FOOT_TOLERANCE off the capture's lower ankle (scaled, its floor contact on the rest ankle
    height): there the body moves by the excess.  The limbs still point along the capture's."""
    from machinedancing.core.motion.bvh_retarget import FOOT_TOLERANCE
    from machinedancing.core.motion.retarget import standard_leg_length

    known = smooth_pose(T, seed=13, amplitude=0.9)
    skel = build_skeleton("poser", "A", seed=13)
    index = {r: i for i, r in enumerate(skel.roles)}
    for side in "左右":
        skel.offsets[index[side + "ひざ"]] *= 0.75                       # thigh
        skel.offsets[index[side + "足首"]] *= 1.3                        # shin
    text, motion = capture_bvh(skel, known)
    capture, pose = _convert(text)
    leg = np.linalg.norm(skel.offsets[index["左ひざ"]]) + np.linalg.norm(skel.offsets[index["左足首"]])
    assert capture.scale == pytest.approx(standard_leg_length() / leg)
    heads, _ = STANDARD.forward_kinematics(*STANDARD.pose_to_local(pose))
    ours = heads[:, [STANDARD.index("左足首"), STANDARD.index("右足首")], 1].min(axis=1)
    p = motion["world_pos"]
    theirs = p[:, [index["左足首"], index["右足首"]], 1].min(axis=1)
    rest_ankle = STANDARD.rest_heads[STANDARD.index("左足首"), 1]
    foot_error = ours - (rest_ankle + capture.scale * (theirs - np.percentile(theirs, 1.0)))
    assert np.abs(foot_error).max() <= FOOT_TOLERANCE + 1e-6
    held = np.abs(foot_error) > FOOT_TOLERANCE - 1e-6                   # the body moved to keep the foot
    assert 0 < held.sum() < T // 2
    hips_ours = 0.5 * (heads[:, STANDARD.index("左足"), 1] + heads[:, STANDARD.index("右足"), 1])
    hips_theirs = 0.5 * (p[:, index["左足"], 1] + p[:, index["右足"], 1]) * capture.scale
    offset = hips_ours - hips_theirs
    assert np.ptp(offset[~held]) < 1e-6                                 # elsewhere: the capture's path
    np.testing.assert_allclose(offset[~held], capture.hips_height, atol=1e-6)
    a, b = _world_directions(pose), _capture_directions(skel, motion)
    for role in LIMB_CHILD:
        assert np.degrees(np.arccos(np.clip(np.sum(a[role] * b[role], axis=1), -1, 1))).max() < 1e-4, role
