# SPDX-License-Identifier: GPL-3.0-or-later
"""Baking VMD motions into 79-d poses and joints (core.motion.bake), the npz file and the bake command."""
import math

import numpy as np
import pytest

from machinedancing.core.motion import bake, curves, ik, quat, vmd, vmd_file
from machinedancing.core.cli import dispatch as cli
from machinedancing.core.errors import UserInputError, VmdFormatError
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, STANDARD, Skeleton, pose_rotation_slice

S = STANDARD
H = {n: S.rest_heads[S.index(n)] for n in S.names}
ALL_IK = ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")
LEG_BONES = [n for n in S.names if n.endswith(("足", "ひざ", "足首", "つま先"))] + ["下半身"]
UPPER_BONES = ["上半身", "上半身2", "首", "頭", "左肩", "左腕", "左ひじ", "左手首", "右肩", "右腕", "右ひじ", "右手首"]


def make_motion(keys, ik_enabled=None):
    """keys: {bone: (frames, locations or None, rotations or None)} -> VmdMotion (linear curves)."""
    tracks = [vmd.BoneTrack.linear(name, f, loc, rot) for name, (f, loc, rot) in keys.items()]
    return vmd.VmdMotion.from_bone_tracks(tracks, ik_enabled=ik_enabled)


def random_rotations(rng, n, max_deg):
    return quat.from_axis_angle(rng.normal(size=(n, 3)), np.radians(rng.uniform(0, max_deg, n)))


def pose_world_rotations(pose):
    """(T, J, 4) world rotations of the standard skeleton posed by ``pose``."""
    return S.forward_kinematics(*S.pose_to_local(pose))[1]


# ---------------------------------------------------------------------------- a test-built MMD rig

def reference_rig():
    """The MMD rig a VMD plays on (standard model + semi-standard bones), written out by hand."""
    lower, leg_r = H["下半身"], H["右足"]
    bones = [("全ての親", None, (0, 0, 0)), ("センター", "全ての親", H["センター"]),
             ("グルーブ", "センター", H["センター"] + (0, 0.2, 0)),
             ("腰", "グルーブ", (0, 0.4 * lower[1] + 0.6 * leg_r[1], 0.02 * lower[1])),
             ("上半身", "腰", H["上半身"]), ("上半身2", "上半身", H["上半身2"]), ("首", "上半身2", H["首"]),
             ("頭", "首", H["頭"]), ("下半身", "腰", H["下半身"])]
    for s in "左右":
        bones += [(s + "肩", "上半身2", H[s + "肩"]), (s + "腕", s + "肩", H[s + "腕"]),
                  (s + "腕捩", s + "腕", (H[s + "腕"] + H[s + "ひじ"]) / 2), (s + "ひじ", s + "腕捩", H[s + "ひじ"]),
                  (s + "手捩", s + "ひじ", (H[s + "ひじ"] + H[s + "手首"]) / 2),
                  (s + "手首", s + "手捩", H[s + "手首"]),
                  ("腰キャンセル" + s, "下半身", H[s + "足"]), (s + "足", "腰キャンセル" + s, H[s + "足"]),
                  (s + "ひざ", s + "足", H[s + "ひざ"]), (s + "足首", s + "ひざ", H[s + "足首"]),
                  (s + "つま先", s + "足首", H[s + "つま先"]),
                  (s + "足IK親", "全ての親", H[s + "足ＩＫ"] * (1, 0, 1)), (s + "足ＩＫ", s + "足IK親", H[s + "足ＩＫ"]),
                  (s + "つま先ＩＫ", s + "足ＩＫ", H[s + "つま先ＩＫ"])]
    names = [b[0] for b in bones]
    return Skeleton(names=tuple(names), names_en=tuple(names),
                    parents=np.array([-1 if b[1] is None else names.index(b[1]) for b in bones]),
                    rest_heads=np.array([b[2] for b in bones], dtype=float))


def reference_fk(rig, keyed_rot, keyed_loc, T):
    """Direct FK of the reference rig: keyed (T, 4) rotations / (T, 3) translations by name."""
    rot = quat.identity((T, rig.num_bones))
    loc = np.zeros((T, rig.num_bones, 3))
    for name, q in keyed_rot.items():
        rot[:, rig.index(name)] = q
    for name, t in keyed_loc.items():
        loc[:, rig.index(name)] = t
    for s in "左右":
        rot[:, rig.index("腰キャンセル" + s)] = quat.conjugate(rot[:, rig.index("腰")])
    return rig.forward_kinematics(rot, loc)


def twist_axis(a, b):
    d = H[b] - H[a]
    return d / np.linalg.norm(d)


@pytest.fixture(scope="module")
def folded_case():
    """Keys on the centre chain, the arms (with twists), the legs; IK off: pure FK to compare."""
    rng = np.random.default_rng(7)
    frames = np.array([0, 10, 20])
    T = frames.size
    rot_keys = {n: random_rotations(rng, T, 60) for n in
                ("全ての親", "センター", "グルーブ", "腰", "上半身", "上半身2", "首", "下半身", "左肩", "左腕",
                 "左ひじ", "左手首", "右腕", "右ひじ", "左足", "左ひざ", "左足首", "右足", "右ひざ")}
    for twist, a, b in (("左腕捩", "左腕", "左ひじ"), ("右手捩", "右ひじ", "右手首")):
        rot_keys[twist] = quat.from_axis_angle(np.broadcast_to(twist_axis(a, b), (T, 3)),
                                               np.radians(rng.uniform(-80, 80, T)))
    loc_keys = {n: rng.normal(size=(T, 3)) for n in ("全ての親", "センター", "グルーブ")}
    keys = {n: (frames, loc_keys.get(n), q) for n, q in rot_keys.items()}
    keys["左ひじ"] = (frames, rng.normal(size=(T, 3)), rot_keys["左ひじ"])   # not movable: ignored
    keys["左人指１"] = (frames, None, random_rotations(rng, T, 90))           # unknown to the rig
    motion = make_motion(keys, ik_enabled={n: False for n in ALL_IK})
    stored = motion.bone_tracks()                                           # float32 as in a file
    rig = reference_rig()
    pos, wrot = reference_fk(rig, {n: stored[n].rotations for n in rot_keys},
                             {n: stored[n].locations for n in loc_keys}, T)
    return bake.bake_motion(motion, frames=frames), rig, pos, wrot


def test_folded_bones_reproduce_a_direct_fk_of_the_mmd_rig(folded_case):
    baked, rig, pos, wrot = folded_case
    for j, name in enumerate(S.names):
        np.testing.assert_allclose(baked.joints[:, j], pos[:, rig.index(name)], rtol=0, atol=1e-5,
                                   err_msg=name)
    # the pose's world rotations are the rig's (twists folded into 腕 / ひじ, the centre chain into the body)
    world = pose_world_rotations(baked.pose)
    frame_bone = {"左腕": "左腕捩", "右ひじ": "右手捩"}
    for name in POSE_ROTATION_BONES:
        ref = wrot[:, rig.index(frame_bone.get(name, name))]
        err = quat.angle_between(world[:, S.index(name)], ref)
        assert err.max() < 1e-5, name


def test_pose_joints_match_exactly_below_the_waist_and_up_to_the_centre_turn_above(folded_case):
    baked, rig, pos, wrot = folded_case
    from_pose = S.joints_from_pose(baked.pose)
    legs = [S.index(n) for n in LEG_BONES]
    np.testing.assert_allclose(from_pose[:, legs], baked.joints[:, legs], atol=2e-5)
    # above the waist: one rigid shift (R - I)(head(上半身) - head(下半身)), R the centre chain's turn
    r_centre = wrot[:, rig.index("腰")]
    shift = quat.rotate(r_centre, H["上半身"] - H["下半身"]) - (H["上半身"] - H["下半身"])
    for name in UPPER_BONES:
        j = S.index(name)
        np.testing.assert_allclose(baked.joints[:, j] - from_pose[:, j], shift, atol=2e-5, err_msg=name)
    assert np.linalg.norm(shift, axis=1).max() > 0.01                      # the case does turn the centre
    assert np.linalg.norm(shift, axis=1).max() <= 2 * np.linalg.norm(H["上半身"] - H["下半身"]) + 1e-9


def test_all_parent_moves_the_whole_body_and_the_ik_goals_rigidly():
    rest = bake.bake_motion(make_motion({"センター": ([0], None, None)}), frames=[0.0])
    r = quat.from_axis_angle(np.array([0.3, 1.0, -0.2]), 1.1)
    t = np.array([2.0, -1.5, 4.0])
    moved = bake.bake_motion(make_motion({"全ての親": ([0], t[None], r[None])}), frames=[0.0])
    stored = make_motion({"全ての親": ([0], t[None], r[None])}).bone_tracks()["全ての親"]
    expected = quat.rotate(stored.rotations[0], rest.joints[0]) + stored.locations[0]
    np.testing.assert_allclose(moved.joints[0], expected, atol=1e-9)


def test_leg_ik_parent_moves_the_foot_goal():
    goal_shift = np.array([[0.0, 1.5, -1.0]])
    baked = bake.bake_motion(make_motion({"左足IK親": ([0], goal_shift, None)}), frames=[0.0])
    ankle = baked.joints[0, S.index("左足首")]
    np.testing.assert_allclose(baked.joints[0, S.index("左足ＩＫ")], H["左足ＩＫ"] + goal_shift[0], atol=1e-6)
    np.testing.assert_allclose(ankle, H["左足ＩＫ"] + goal_shift[0], atol=1e-5)


def test_bake_poses_gives_the_ik_goals_where_the_joints_are():
    """``bake_poses(ik_goals=True)``: the IK bones' world heads, moved by 全ての親 and 足IK親 too (what
    the Blender import keys the rig's IK targets at), equal to bake_motion's joints there."""
    r = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.7)
    motion = make_motion({"全ての親": ([0, 10], np.array([[0.0, 0.0, 0.0], [2.0, 0.5, -1.0]]), np.array([r, r])),
                          "左足IK親": ([0], np.array([[0.0, 1.0, 0.5]]), None),
                          "右足ＩＫ": ([0, 10], np.array([[0.0, 0.0, 0.0], [0.5, 1.0, -2.0]]), None)})
    frames = np.arange(0.0, 11.0)
    pose, goals = bake.bake_poses(motion, frames, ik_goals=True)
    baked = bake.bake_motion(motion, frames=frames)
    np.testing.assert_array_equal(pose, baked.pose)
    assert set(goals) == {c.ik_bone for c in STANDARD.ik_chains}
    for name, goal in goals.items():
        np.testing.assert_allclose(goal, baked.joints[:, S.index(name)], atol=1e-12)


def test_twist_keys_are_reduced_to_their_axis():
    axis = twist_axis("左腕", "左ひじ")
    twist = quat.from_axis_angle(axis, 0.8)
    off_axis = quat.multiply(quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.5), twist)
    motion = make_motion({"左腕捩": ([0], None, off_axis[None])}, ik_enabled={n: False for n in ALL_IK})
    baked = bake.bake_motion(motion, frames=[0.0])
    stored = motion.bone_tracks()["左腕捩"].rotations[0]
    expected = quat.normalize(np.concatenate([axis * (stored[:3] @ axis), stored[3:]]))
    elbow, wrist = S.index("左ひじ"), S.index("左手首")
    moved = {wrist}
    for j in range(S.num_bones):
        if j not in moved:
            np.testing.assert_allclose(baked.joints[0, j], S.rest_heads[j], atol=1e-6)  # elbow stays on the axis
    np.testing.assert_allclose(baked.joints[0, wrist],
                               H["左ひじ"] + quat.rotate(expected, H["左手首"] - H["左ひじ"]), atol=1e-6)
    arm = baked.pose[0, pose_rotation_slice(POSE_ROTATION_BONES.index("左腕"))]
    assert quat.angle_between(arm, expected) < 1e-6
    assert quat.angle_between(arm, off_axis) > 0.4                          # the swing part was dropped


def test_waist_turns_the_body_but_the_legs_keep_their_direction():
    q = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.6)
    ik_off = {n: False for n in ALL_IK}
    rest = bake.bake_motion(make_motion({"センター": ([0], None, None)}, ik_off), frames=[0.0])
    baked = bake.bake_motion(make_motion({"腰": ([0], None, q[None])}, ik_off), frames=[0.0])
    waist = np.array([0.0, 0.4 * H["下半身"][1] + 0.6 * H["右足"][1], 0.02 * H["下半身"][1]])
    for side in "左右":
        thigh, knee = S.index(side + "足"), S.index(side + "ひざ")
        np.testing.assert_allclose(baked.joints[0, thigh], waist + quat.rotate(q, H[side + "足"] - waist), atol=1e-6)
        np.testing.assert_allclose(baked.joints[0, knee] - baked.joints[0, thigh],
                                   rest.joints[0, knee] - rest.joints[0, thigh], atol=1e-6)
    head = S.index("頭")
    np.testing.assert_allclose(baked.joints[0, head], waist + quat.rotate(q, H["頭"] - waist), atol=1e-6)


# ---------------------------------------------------------------------------- IK in the bake

def test_ik_property_frames_switch_between_ik_and_keyed_fk():
    frames = np.arange(0, 21)
    thigh = np.repeat(quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), -0.5)[None], 21, axis=0)
    goal = np.repeat(np.array([[0.2, 2.5, -1.5]]), 21, axis=0)                # left foot lifted forward
    motion = make_motion({"左足": (frames, None, thigh), "左足ＩＫ": (frames, goal, None),
                          "右足ＩＫ": (frames, goal * (1, 1, 0), None)})
    motion.properties = [vmd.PropertyFrame.make(0, True, {"左足ＩＫ": False}),
                         vmd.PropertyFrame.make(10, True, {"左足ＩＫ": True, "左つま先ＩＫ": False})]
    baked = bake.bake_motion(motion)
    assert baked.frames.tolist() == frames.tolist()
    ankle = baked.joints[:, S.index("左足首")]
    goal_pos = baked.joints[:, S.index("左足ＩＫ")]
    err = np.linalg.norm(ankle - goal_pos, axis=1)
    assert err[:10].min() > 1.0 and err[10:].max() < 1e-5
    # IK off: the keyed thigh rotation, rest knee, as pure FK
    stored = motion.bone_tracks()["左足"].rotations[0]
    i = POSE_ROTATION_BONES.index("左足")
    for f in range(10):
        assert quat.angle_between(baked.pose[f, pose_rotation_slice(i)], stored) < 1e-6
    # the right leg's IK stays on throughout
    right = np.linalg.norm(baked.joints[:, S.index("右足首")] - baked.joints[:, S.index("右足ＩＫ")], axis=1)
    assert right.max() < 1e-5
    # toe IK: on for the right foot (the toe reaches its goal), off for the left from frame 10
    toe_r = np.linalg.norm(baked.joints[:, S.index("右つま先")] - baked.joints[:, S.index("右つま先ＩＫ")], axis=1)
    toe_l = np.linalg.norm(baked.joints[10:, S.index("左つま先")] - baked.joints[10:, S.index("左つま先ＩＫ")], axis=1)
    assert toe_r.max() < 1e-4 and toe_l.min() > 0.1


def _bake_one_at_a_time(monkeypatch, motion, frames):
    """The bake with every IK chain solved on its own and FK one bone at a time (the way the
    bake worked before chains and hierarchy levels were batched)."""
    with monkeypatch.context() as m:
        m.setattr(bake, "_chain_groups", lambda skel: [[c] for c in skel.ik_chains])
        m.setattr(bake, "_levels", lambda skel, bones: [np.array([j]) for j in bones])
        return bake.bake_motion(motion, frames=frames)


def test_batched_ik_and_fk_equal_one_chain_and_one_bone_at_a_time(monkeypatch):
    """Left and right chains solved together, FK a level at a time: the same bake, with IK on
    and off on different frames per side (the partial-frame path)."""
    rng = np.random.default_rng(5)
    frames = np.arange(0, 60, 3)
    n = frames.shape[0]
    keys = {name: (frames, None, random_rotations(rng, n, 40.0))
            for name in ("下半身", "上半身", "左足", "右足", "左ひざ", "右足首", "左腕", "右ひじ")}
    keys["センター"] = (frames, rng.normal(scale=0.5, size=(n, 3)), None)
    keys["左足ＩＫ"] = (frames, np.array([1.0, 2.0, -1.0]) + rng.normal(scale=0.8, size=(n, 3)), None)
    keys["右足ＩＫ"] = (frames, np.array([-1.0, 1.5, 0.5]) + rng.normal(scale=0.8, size=(n, 3)), None)
    keys["右つま先ＩＫ"] = (frames, rng.normal(scale=0.5, size=(n, 3)), None)
    motion = make_motion(keys)
    motion.properties = [vmd.PropertyFrame.make(0, True, {"左足ＩＫ": False}),
                         vmd.PropertyFrame.make(20, True, {"左足ＩＫ": True, "右つま先ＩＫ": False}),
                         vmd.PropertyFrame.make(41, True, {"右足ＩＫ": False, "右つま先ＩＫ": True})]
    at = np.arange(0.0, 57.5, 0.5)
    groups = bake._chain_groups(bake._rig_for(STANDARD).rig)
    assert [len(g) for g in groups] == [2, 2]              # the legs together, the toes together
    batched = bake.bake_motion(motion, frames=at)
    single = _bake_one_at_a_time(monkeypatch, motion, at)
    np.testing.assert_allclose(batched.pose, single.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(batched.joints, single.joints, rtol=0, atol=1e-12)
    ankle = batched.joints[:, S.index("左足首")] - batched.joints[:, S.index("左足ＩＫ")]
    assert np.linalg.norm(ankle[at < 20], axis=1).min() > 1e-3       # IK off there: the test sees both paths


@pytest.mark.parametrize("properties", [[], [(0, {"左足ＩＫ": False}), (7, {"左足ＩＫ": True})]],
                         ids=["IK on throughout", "left leg IK off at first, its toe IK on"])
def test_bones_under_an_ik_chain_on_throughout_skip_the_fk_before_the_ik(monkeypatch, properties):
    """The FK before the IK leaves out the bones below the root of a chain that is on at every
    frame (the IK recomputes them), but not below a chain off on some frame: the bake is the same,
    bit for bit, as with every bone's FK before the IK."""
    rng = np.random.default_rng(11)
    frames = np.arange(0, 30, 3)
    n = frames.shape[0]
    keys = {name: (frames, None, random_rotations(rng, n, 30.0))
            for name in ("下半身", "左足", "右足", "左ひざ", "左足首", "右足首", "左つま先")}
    keys["センター"] = (frames, rng.normal(scale=0.5, size=(n, 3)), None)
    keys["左足ＩＫ"] = (frames, np.array([1.0, 2.0, -1.0]) + rng.normal(scale=0.8, size=(n, 3)), None)
    keys["右足ＩＫ"] = (frames, np.array([-1.0, 1.5, 0.5]) + rng.normal(scale=0.8, size=(n, 3)), None)
    motion = make_motion(keys)
    motion.properties = [vmd.PropertyFrame.make(f, True, on) for f, on in properties]
    src = bake._rig_for(STANDARD).rig
    at = np.arange(0.0, 27.5, 0.5)
    ik_on = {c.ik_bone: motion.ik_enabled(c.ik_bone, at) for c in src.ik_chains}
    before = set(bake._bones_before_ik(src, ik_on).tolist())
    left_knee, right_knee = src.index("左ひざ"), src.index("右ひざ")
    assert right_knee not in before and src.index("右足") in before      # the root's head is computed
    assert (left_knee in before) == bool(properties)
    skipped = bake.bake_motion(motion, frames=at)
    with monkeypatch.context() as m:
        m.setattr(bake, "_bones_before_ik", lambda skel, on: np.arange(skel.num_bones))
        every = bake.bake_motion(motion, frames=at)
    assert skipped.pose.tobytes() == every.pose.tobytes()
    assert skipped.joints.tobytes() == every.joints.tobytes()


def test_knees_of_a_crouch_bend_forward_only():
    frames = np.arange(0, 31)
    centre = np.zeros((31, 3))
    centre[:, 1] = -np.linspace(0.0, 3.0, 31)                             # crouch by lowering the centre
    baked = bake.bake_motion(make_motion({"センター": (frames, centre, None)}))
    for side in "左右":
        knee = baked.pose[:, pose_rotation_slice(POSE_ROTATION_BONES.index(side + "ひざ"))].astype(float)
        theta = ik.hinge_angle_x(knee)
        lo, hi = ik.KNEE_LIMITS_RAD
        assert theta.min() >= lo - 1e-6 and theta.max() <= hi + 1e-6
        assert np.all(np.diff(theta) < 1e-6)                              # deeper and deeper
        assert theta[-1] < math.radians(-60)
        err = np.linalg.norm(baked.joints[:, S.index(side + "足首")] - baked.joints[:, S.index(side + "足ＩＫ")], axis=1)
        assert err[1:].max() < 1e-5
        # the knee goes forward (-Z) of the hip-ankle line
        assert np.all(baked.joints[1:, S.index(side + "ひざ")][:, 2] < baked.joints[1:, S.index(side + "足首")][:, 2])


# ---------------------------------------------------------------------------- frames, signs, files

def test_fractional_frames_in_any_order():
    centre = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 3.0]])
    spin = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array([0.0, 2.0]))
    motion = make_motion({"センター": ([0, 10], centre, None), "上半身": ([0, 10], None, spin)})
    shuffled = np.array([7.75, 2.5, 0.0, 12.0, 5.0])
    a = bake.bake_motion(motion, frames=shuffled)
    order = np.argsort(shuffled)
    b = bake.bake_motion(motion, frames=shuffled[order])
    np.testing.assert_array_equal(a.pose[order], b.pose)
    np.testing.assert_array_equal(a.frames, shuffled)
    row = int(np.flatnonzero(shuffled == 2.5)[0])
    np.testing.assert_allclose(a.pose[row, :3], [0.0, 0.25, 0.75], atol=1e-6)  # linear curves
    np.testing.assert_allclose(a.pose[shuffled == 12.0, :3], [[0.0, 1.0, 3.0]], atol=1e-6)  # hold
    upper = a.pose[row, pose_rotation_slice(0)]
    assert quat.angle_between(upper, curves.sample_track(motion.bone_tracks()["上半身"], [2.5])[1][0]) < 1e-6


def test_quaternion_signs_are_continuous_and_start_with_w_positive():
    frames = np.arange(12)
    angles = np.radians(frames * 40.0)
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), angles)
    q *= np.where(frames % 2 == 0, -1.0, 1.0)[:, None]                      # keys stored with flipping signs
    motion = make_motion({"上半身": (frames, None, q), "左腕": (frames, None, q[::-1])})
    baked = bake.bake_motion(motion)
    quats = baked.pose[:, 3:].reshape(len(frames), 19, 4).astype(float)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-6)
    assert np.all(np.sum(quats[1:] * quats[:-1], axis=-1) >= 0.0)
    assert np.all(quats[0, :, 3] >= 0.0)
    upper = quats[:, 0]
    assert np.all(quat.angle_between(upper, q) < 1e-5)
    assert upper[-1, 3] < 0                                                # 440°: continuity, not w >= 0


def test_default_frames_follow_fps_up_to_the_last_bone_key():
    motion = make_motion({"センター": ([0, 95], None, None), "頭": ([3], None, None)})
    assert bake.bake_motion(motion).frames.shape == (96,)
    b = bake.bake_motion(motion, fps=10.0)
    np.testing.assert_allclose(b.frames, np.arange(32) * 3.0)
    assert b.fps == 10.0 and b.pose.dtype == np.float32 and b.pose.shape == (32, 79)
    assert b.joints.shape == (32, 26, 3) and b.joint_names == S.names


def test_signs_are_continuous_across_chunks_whatever_the_frame_order(monkeypatch):
    """Chunks are baked in time order and their signs joined: the same poses as one chunk."""
    frames = np.arange(40)
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(frames * 50.0))
    q *= np.where(frames % 3 == 0, -1.0, 1.0)[:, None]
    motion = make_motion({"上半身": (frames, None, q), "左足ＩＫ": (frames, np.sin(frames)[:, None] * [1, 1, 0.5], None)})
    shuffled = np.random.default_rng(3).permutation(np.arange(0.0, 39.5, 0.5))
    whole = bake.bake_motion(motion, frames=shuffled)
    monkeypatch.setattr(bake, "_CHUNK", 7)
    chunked = bake.bake_motion(motion, frames=shuffled)
    np.testing.assert_allclose(chunked.pose, whole.pose, rtol=0, atol=1e-12)
    np.testing.assert_allclose(chunked.joints, whole.joints, rtol=0, atol=1e-12)
    quats = whole.pose[np.argsort(shuffled), 3:].reshape(len(shuffled), 19, 4).astype(float)
    assert np.all(np.sum(quats[1:] * quats[:-1], axis=-1) >= 0.0) and np.all(quats[0, :, 3] >= 0.0)


@pytest.mark.parametrize("last_frame, fps", [(300_000, 30.0), (999_990, 30.0), (7_200, 1000.0)])
def test_a_bake_longer_than_the_cap_is_refused_before_allocating(tmp_path, last_frame, fps):
    """A 305-byte file with one key at frame 999,990 baked a million samples (48 s, 3 GB)."""
    import tracemalloc

    src = tmp_path / "stray.vmd"
    vmd_file.write_vmd(make_motion({"頭": ([0, last_frame], None, None)}), src)
    motion = vmd_file.read_vmd(src)
    tracemalloc.start()
    try:
        with pytest.raises(UserInputError) as info:
            bake.bake_motion(motion, fps=fps)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(info.value)
    assert f"frame {last_frame}" in message and "--fps" in message and "trim the dance" in message
    assert "\n" not in message and "stray.vmd" in message
    assert peak < 2_000_000                                   # nothing per sample (~1 KB each)


def test_the_longest_accepted_bake_stays_well_under_a_gigabyte():
    """Peak memory of a bake = working memory of one chunk + a per-sample part, extrapolated to
    MAX_SAMPLES (the old whole-length float64 sign pass took ~3 KB per sample)."""
    import tracemalloc

    motion = make_motion({"頭": ([0, 10], None, None), "左足ＩＫ": ([0, 5], np.ones((2, 3)), None)})
    peaks = {}
    for n in (2 * bake._CHUNK, 3 * bake._CHUNK):
        frames = np.arange(n, dtype=float)
        tracemalloc.start()
        try:
            bake.bake_motion(motion, frames=frames)
            peaks[n] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    per_sample = (peaks[3 * bake._CHUNK] - peaks[2 * bake._CHUNK]) / bake._CHUNK
    assert per_sample < 1200                                  # pose float32 + joints float64 + frames
    worst = peaks[3 * bake._CHUNK] + per_sample * (bake.MAX_SAMPLES - 3 * bake._CHUNK)
    assert worst < 400e6
    assert bake.MAX_SAMPLES >= 2 * 3600 * 30                  # two hours at 30 fps still bake


def test_bake_poses_equals_bake_motion_and_takes_any_number_of_frames(monkeypatch):
    """Training and evaluation bake N windows × 48 samples: more than one bake_motion may take."""
    frames = np.arange(60)
    q = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(frames * 70.0))
    motion = make_motion({"上半身": (frames, None, q), "センター": ([0, 59], np.array([[0, 0, 0], [1, 2, 3.0]]), None)})
    wanted = np.random.default_rng(5).uniform(-3.0, 62.0, 300)
    reference = bake.bake_motion(motion, frames=wanted).pose
    poses = bake.bake_poses(motion, wanted)
    assert poses.dtype == np.float32 and poses.shape == (300, 79)
    np.testing.assert_allclose(poses, reference, rtol=0, atol=1e-12)
    monkeypatch.setattr(bake, "MAX_SAMPLES", 100)
    monkeypatch.setattr(bake, "_CHUNK", 64)
    with pytest.raises(ValueError, match="at most 100 frames"):
        bake.bake_motion(motion, frames=wanted)
    np.testing.assert_allclose(bake.bake_poses(motion, wanted), reference, rtol=0, atol=1e-12)   # signs joined over chunks


def test_bake_poses_computing_only_the_heads_it_needs_equals_bake_motion_with_ik():
    """bake_poses leaves out the heads no IK chain or pose reads (arms, head): the same poses, bit
    for bit, with every IK chain, the parent bones and the twist bones keyed."""
    rng = np.random.default_rng(11)
    frames = np.arange(0, 40, 4)
    n = frames.shape[0]
    keys = {name: (frames, None, random_rotations(rng, n, 35.0))
            for name in ("全ての親", "グルーブ", "腰", "下半身", "上半身", "左足", "右ひざ", "左腕", "左腕捩", "右手捩",
                         "頭", "左足首")}
    keys["センター"] = (frames, rng.normal(scale=0.5, size=(n, 3)), None)
    keys["全ての親"] = (frames, rng.normal(scale=0.5, size=(n, 3)), keys["全ての親"][2])
    for ik_bone, at in (("左足ＩＫ", [1.0, 2.0, -1.0]), ("右足ＩＫ", [-1.0, 1.5, 0.5]), ("左つま先ＩＫ", [1.0, 0.2, -2.0])):
        keys[ik_bone] = (frames, np.array(at) + rng.normal(scale=0.6, size=(n, 3)), None)
    motion = make_motion(keys)
    at = np.arange(0.0, 37.0, 0.5)
    np.testing.assert_array_equal(bake.bake_poses(motion, at), bake.bake_motion(motion, frames=at).pose)


def test_unknown_bones_change_nothing():
    rng = np.random.default_rng(3)
    base = {"センター": ([0, 5], rng.normal(size=(2, 3)), random_rotations(rng, 2, 40)),
            "左腕": ([0, 5], None, random_rotations(rng, 2, 40))}
    extra = dict(base, **{"右髪１": ([0, 5], rng.normal(size=(2, 3)), random_rotations(rng, 2, 40)),
                          "なぞボーン": ([2], None, random_rotations(rng, 1, 40))})
    a = bake.bake_motion(make_motion(base))
    b = bake.bake_motion(make_motion(extra))
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.joints, b.joints)


def test_a_motion_without_bone_keys_is_refused():
    empty = vmd.VmdMotion.from_bone_tracks([])
    with pytest.raises(VmdFormatError, match="no bone keys"):
        bake.bake_motion(empty)


@pytest.mark.parametrize("bone, location, rotation", [
    ("センター", [np.nan, 0.0, 0.0], None),
    ("左足ＩＫ", [1e30, 0.0, 0.0], None),                         # overflows the IK otherwise
    ("上半身", None, [0.0, np.inf, 0.0, 1.0]),
])
def test_non_finite_or_absurd_keys_are_refused_naming_bone_frame_and_byte(bone, location, rotation):
    """A well-formed VMD whose float bits are damaged bakes to NaN unless refused (training then
    failed with a traceback in the clustering)."""
    loc = None if location is None else np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], location])
    rot = None if rotation is None else np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0], rotation])
    motion = vmd_file.parse_vmd(vmd_file.serialize_vmd(make_motion({"左腕": ([0, 9], None, None),
                                                           bone: ([0, 5, 10], loc, rot)})),
                           path="damaged.vmd")
    with pytest.raises(VmdFormatError) as info:
        bake.bake_motion(motion)
    err = info.value
    assert (err.section, str(err.path)) == ("bone keys", "damaged.vmd")
    assert bone in str(err) and "frame 10" in str(err) and "\n" not in str(err)
    record = (err.offset - 54) // 111                              # header 50 + count 4, records 111 bytes
    assert (err.offset - 54) % 111 == 0 and motion.bones["frame"][record] == 10
    assert vmd.decode_name(motion.bones["name"][record]) == bone


def test_a_damaged_key_of_a_bone_the_bake_does_not_use_is_ignored():
    """The bake reads only its source rig's bones: a finger's NaN key bakes as if it were absent."""
    keys = {"左腕": ([0, 9], None, None), "センター": ([0, 5], np.array([[0, 0, 0], [0, 1.0, 0]]), None)}
    damaged = dict(keys, 左人指１=([0, 5], None, np.array([[0, 0, 0, 1.0], [np.nan, 0, 0, 1.0]])))
    a = bake.bake_motion(vmd_file.parse_vmd(vmd_file.serialize_vmd(make_motion(damaged))))
    b = bake.bake_motion(make_motion(keys))
    assert np.all(np.isfinite(a.pose))
    np.testing.assert_array_equal(a.pose, b.pose)


def test_save_baked_writes_plain_arrays(tmp_path):
    motion = make_motion({"センター": ([0, 30], np.array([[0, 0, 0], [1, 2, 3.0]]), None)})
    baked = bake.bake_motion(motion, fps=15.0)
    out = tmp_path / "dance.npz"
    bake.save_baked(out, baked)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dance.npz"]
    with np.load(out, allow_pickle=False) as data:
        assert sorted(data.files) == ["fps", "frames", "joint_names", "joints", "pose"]
        assert data["pose"].dtype == np.float32 and data["pose"].shape == (16, 79)
        np.testing.assert_array_equal(data["pose"], baked.pose)
        np.testing.assert_allclose(data["joints"], baked.joints, atol=1e-5)
        assert data["joint_names"].dtype.kind == "U" and tuple(data["joint_names"]) == S.names
        assert float(data["fps"]) == 15.0
        np.testing.assert_array_equal(data["frames"], baked.frames)


# ---------------------------------------------------------------------------- the bake command

def test_bake_command_writes_the_npz(tmp_path, capsys):
    src = tmp_path / "in.vmd"
    vmd_file.write_vmd(make_motion({"センター": ([0, 60], np.array([[0, 0, 0], [0, -1, 0.0]]), None)}), src)
    out = tmp_path / "out.npz"
    assert cli.main(["bake", str(src), "-o", str(out), "--fps", "15"]) == 0
    assert "31 poses" in capsys.readouterr().out
    with np.load(out, allow_pickle=False) as data:
        assert data["pose"].shape == (31, 79) and float(data["fps"]) == 15.0
        np.testing.assert_allclose(data["pose"][-1, :3], [0, -1, 0], atol=1e-6)


@pytest.mark.parametrize("case", ["truncated", "not a vmd", "bad fps", "directory out"])
def test_bake_command_reports_bad_input_in_one_line(tmp_path, capsys, case):
    src = tmp_path / "in.vmd"
    vmd_file.write_vmd(make_motion({"センター": ([0, 60], None, None)}), src)
    out = tmp_path / "out.npz"
    args = ["bake", str(src), "-o", str(out)]
    if case == "truncated":
        src.write_bytes(src.read_bytes()[:70])
    elif case == "not a vmd":
        src.write_bytes(b"RIFF" + bytes(100))
    elif case == "bad fps":
        args += ["--fps", "-3"]
    else:
        args[-1] = str(tmp_path)
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("machinedancing: error:") and "\n" not in err and "Traceback" not in err
    assert not out.exists()


def test_bake_help_documents_the_npz_layout(capsys):
    with pytest.raises(SystemExit):
        cli.main(["bake", "--help"])
    text = capsys.readouterr().out
    for needle in ("(T, 79) float32", "joint_names", "(T, 26, 3)", "x, y, z, w", "fps", "MMD units"):
        assert needle in text


# ---------------------------------------------------------------------------- the shared dances

DANCES = ("wavefile_v2.vmd", "galaxias_miku_v2.vmd", "magic_of_xyz.vmd", "suki_yuki_maji_magic.vmd")
THIGH_SHIN = (np.linalg.norm(H["左ひざ"] - H["左足"]), np.linalg.norm(H["左足首"] - H["左ひざ"]))
REACH_MARGIN = 0.05


@pytest.fixture(scope="module")
def shared_bakes(shared_mmd):
    out = {}
    for name in DANCES:
        motion = vmd_file.read_vmd(shared_mmd / name)
        out[name] = (motion, bake.bake_motion(motion))
    return out


def test_shared_dances_batched_bake_equals_one_chain_and_one_bone_at_a_time(shared_mmd, monkeypatch):
    motion = vmd_file.read_vmd(shared_mmd / "wavefile_v2.vmd")
    frames = np.arange(0.0, 1200.0)
    batched = bake.bake_motion(motion, frames=frames)
    single = _bake_one_at_a_time(monkeypatch, motion, frames)
    np.testing.assert_allclose(batched.pose, single.pose, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched.joints, single.joints, rtol=0, atol=1e-9)


def test_shared_dances_ankles_reach_their_ik_goals(shared_bakes):
    lines = []
    for name, (_, baked) in shared_bakes.items():
        errors = []
        for side in "左右":
            hip = baked.joints[:, S.index(side + "足")]
            goal = baked.joints[:, S.index(side + "足ＩＫ")]
            dist = np.linalg.norm(goal - hip, axis=1)
            within = (dist < sum(THIGH_SHIN) - REACH_MARGIN) & (dist > abs(THIGH_SHIN[0] - THIGH_SHIN[1]) + REACH_MARGIN)
            assert within.mean() > 0.5, (name, side)
            errors.append(np.linalg.norm(baked.joints[within, S.index(side + "足首")] - goal[within], axis=1))
        e = np.concatenate(errors)
        lines.append(f"{name}: {e.size} leg-frames within reach, ankle-goal median {np.median(e):.2e} "
                     f"max {e.max():.2e} MMD units")
        assert e.max() <= 0.05, lines[-1]
    print("\n" + "\n".join(lines))


def test_shared_dances_knees_never_bend_backwards(shared_bakes):
    lo, hi = ik.KNEE_LIMITS_RAD
    for name, (_, baked) in shared_bakes.items():
        for side in "左右":
            q = baked.pose[:, pose_rotation_slice(POSE_ROTATION_BONES.index(side + "ひざ"))].astype(float)
            np.testing.assert_allclose(q[:, 1:3], 0.0, atol=1e-6)
            theta = ik.hinge_angle_x(q)
            assert theta.min() >= lo - 1e-5 and theta.max() <= hi + 1e-5, (name, side)


def test_shared_dances_pose_quaternions_are_unit_and_continuous(shared_bakes):
    for name, (_, baked) in shared_bakes.items():
        q = baked.pose[:, 3:].reshape(-1, 19, 4).astype(float)
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
        assert np.all(np.sum(q[1:] * q[:-1], axis=-1) >= 0.0), name
        assert np.all(q[0, :, 3] >= 0.0), name
        assert np.isfinite(baked.pose).all() and np.isfinite(baked.joints).all()


def test_shared_dances_pose_describes_the_fk_body(shared_bakes):
    """joints_from_pose(pose) gives the baked joints: exactly for the legs, and for the upper body up
    to the centre-turn shift (the shared dances turn only センター among the centre chain)."""
    for name, (motion, baked) in shared_bakes.items():
        tracks = motion.bone_tracks()
        assert not {"全ての親", "グルーブ", "腰"} & set(tracks)
        from_pose = S.joints_from_pose(baked.pose)
        legs = [S.index(n) for n in LEG_BONES]
        np.testing.assert_allclose(from_pose[:, legs], baked.joints[:, legs], atol=2e-4, err_msg=name)
        turn = curves.sample_track(tracks["センター"], baked.frames)[1]
        d = H["上半身"] - H["下半身"]
        shift = quat.rotate(turn, d) - d
        for bone in UPPER_BONES:
            j = S.index(bone)
            np.testing.assert_allclose(baked.joints[:, j] - from_pose[:, j], shift, atol=2e-4, err_msg=(name, bone))
        d = H["センター"] - H["下半身"]
        c = S.index("センター")
        np.testing.assert_allclose(baked.joints[:, c] - from_pose[:, c], quat.rotate(turn, d) - d, atol=2e-4)
