# SPDX-License-Identifier: GPL-3.0-or-later
"""Planting the feet: a standing foot held where it landed, no jumps, the lowest sole on the floor,
the upper body untouched; contacts from the motion's own height and speed."""
import numpy as np
import pytest

from machinedancing.core.motion import foot_contact, foot_planting
from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, STANDARD, pose_rotation_slice
from step_builders import bounce_sequence, glide_sequence, step_sequence

LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE = range(4)
def test_a_standing_foot_stays_where_it_landed_and_steps_without_a_jump():
    raw, swing = step_sequence()
    planted = foot_planting.plant_feet(raw)
    joints = STANDARD.joints_from_pose(planted.pose)
    ankle = joints[:, STANDARD.index("左足首")]
    on = planted.contacts[:, LEFT_ANKLE]
    # both stances found (the raw foot slides at 0.45 u/s), not the swing's airborne middle
    assert on[5:38].all() and on[60:95].all() and not on[44:51].any()
    edges = np.flatnonzero(np.diff(on.astype(int)))
    for a, b in zip(np.r_[0, edges[1::2] + 1], np.r_[edges[::2] + 1, on.size]):   # each contact run
        run = ankle[a:b]
        assert np.linalg.norm(run - run[0], axis=-1).max() <= 0.01, (a, b)
    # the second stance is where the step put the foot, 3 u forward
    assert abs(ankle[70, 2] - ankle[20, 2] + 3.0) < 0.3
    # no jump: the planted ankle never moves more in a frame than the raw step does at its fastest
    raw_ankle = STANDARD.joints_from_pose(raw)[:, STANDARD.index("左足首")]
    raw_step = np.linalg.norm(np.diff(raw_ankle, axis=0), axis=-1).max()
    assert np.linalg.norm(np.diff(ankle, axis=0), axis=-1).max() <= 1.5 * raw_step
    # and its speed changes smoothly: no frame-to-frame change of velocity above the raw swing's
    raw_acc = np.linalg.norm(np.diff(raw_ankle, 2, axis=0), axis=-1).max()
    assert np.linalg.norm(np.diff(ankle, 2, axis=0), axis=-1).max() <= 2.0 * raw_acc
    # the right foot never moved and stays
    right = joints[:, STANDARD.index("右足首")]
    assert np.linalg.norm(right - right[0], axis=-1).max() <= 0.01


def test_a_foot_that_never_lifts_is_not_dragged_off_its_own_path():
    """The raw left foot slides on 0.1 u a frame for 4 s while its ankle and toe stand in turn, never
    both free (a generated dance's repeated move did this: the hold carried on over 200 frames and
    the foot ended 10 u off its own path, the centre 9.9 u down for the leg to reach).  The hold
    goes at most MAX_HOLD_OFFSET off the foot's own path (within the frame or two the foot takes to
    start back); there the stance ends, the foot steps back without a jump and stands again, held
    still."""
    T = 120
    t = np.arange(T)
    soles = np.zeros((T, 4, 3))
    soles[..., 1] = foot_contact.SOLE_FLOOR_LEVELS
    soles[:, RIGHT_TOE, 2] = soles[:, LEFT_TOE, 2] = -2.46
    soles[:, [LEFT_ANKLE, LEFT_TOE], 0] += 0.1 * t[:, None]
    contacts = np.zeros((T, 4), dtype=bool)
    contacts[:, LEFT_ANKLE] = t % 20 < 12
    contacts[:, LEFT_TOE] = t % 20 >= 8
    contacts[:, [RIGHT_ANKLE, RIGHT_TOE]] = True
    ankle_goals, toe_goals, held = foot_planting.foot_goals(soles, contacts)
    off = np.hypot(*(ankle_goals[:, 0] - soles[:, LEFT_ANKLE])[:, [0, 2]].T)
    assert off.max() <= foot_planting.MAX_HOLD_OFFSET + 0.2                # (a frame or two of the slide)
    assert 0.9 * foot_planting.MAX_HOLD_OFFSET < off.max()                  # it did hold up to there
    stands = held[:, LEFT_ANKLE] | held[:, LEFT_TOE]
    starts = np.flatnonzero(np.diff(stands.astype(int)) == 1) + 1
    assert starts.size >= 2 and not stands.all()                           # released and standing again
    for a, b in zip(np.flatnonzero(np.diff(np.r_[0, held[:, LEFT_ANKLE].astype(int)]) == 1),
                    np.flatnonzero(np.diff(np.r_[held[:, LEFT_ANKLE].astype(int), 0]) == -1) + 1):
        run = ankle_goals[a:b, 0]
        assert np.linalg.norm(run - run[0], axis=-1).max() <= 0.01, (a, b)
    step = np.linalg.norm(np.diff(ankle_goals[:, 0], axis=0), axis=-1).max()
    # no jump: back over the blend's frames, at most 1.5 times the mean speed of that return, and the slide
    assert step <= 1.5 * (foot_planting.MAX_HOLD_OFFSET + 0.2) / foot_planting.BLEND_FRAMES + 0.2
    np.testing.assert_array_equal(held[:, RIGHT_ANKLE], contacts[:, RIGHT_ANKLE])   # a still foot is held on
    np.testing.assert_allclose(ankle_goals[:, 1], soles[:, RIGHT_ANKLE], atol=1e-12)


def test_planting_leaves_the_upper_body_and_the_centres_path_alone():
    """Every rotation above the legs as it was; the centre's horizontal path too, where a foot stands
    (here throughout: the right foot never moves)."""
    raw, _ = step_sequence()
    rng = np.random.default_rng(3)
    for name in ("上半身", "首", "左腕", "右ひじ", "下半身"):
        cols = pose_rotation_slice(POSE_ROTATION_BONES.index(name))
        q = raw[:, cols] + 0.2 * np.sin(np.arange(raw.shape[0])[:, None] / 7.0 + rng.uniform(0, 6, 4))
        raw[:, cols] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    planted = foot_planting.plant_feet(raw).pose
    legs = {POSE_ROTATION_BONES.index(n) for n in foot_planting.LEG_BONES}
    for k in range(len(POSE_ROTATION_BONES)):
        if k not in legs:
            np.testing.assert_array_equal(planted[:, pose_rotation_slice(k)], raw[:, pose_rotation_slice(k)])
    np.testing.assert_array_equal(planted[:, [0, 2]], raw[:, [0, 2]])


@pytest.mark.parametrize("drift", [-2.0, 1.0])
def test_no_sole_below_the_floor_when_the_raw_motion_sinks_or_floats(drift):
    """The centre sinks 2 u over the dance (the raw feet go through the floor) or floats 1 u (they
    leave it): planted, the lowest sole is on the floor (within 0.02 u) at every frame."""
    raw, _ = step_sequence()
    raw[:, 1] += np.linspace(0.0, drift, raw.shape[0])
    raw_low = foot_contact.sole_heights(foot_contact.sole_points(STANDARD.joints_from_pose(raw))).min(axis=1)
    assert raw_low.min() < -1.5 if drift < 0 else raw_low.max() > 0.8
    planted = foot_planting.plant_feet(raw)
    heights = foot_contact.sole_heights(foot_contact.sole_points(STANDARD.joints_from_pose(planted.pose)))
    assert heights.min() >= -0.02
    assert heights.min(axis=1).max() <= foot_contact.FLOOR_SOFTNESS * np.log(4) + 0.02


def test_floor_offsets_follow_the_lowest_sole_smoothly():
    T = 50
    soles = np.zeros((T, 4, 3))
    soles[..., 1] = foot_contact.SOLE_FLOOR_LEVELS + 1.0
    soles[:, LEFT_TOE, 1] = np.linspace(-0.5, 0.5, T)            # the lowest point, then not
    off = foot_contact.floor_offsets(soles)
    low = foot_contact.sole_heights(soles).min(axis=1)
    assert np.all(off >= -low - 1e-12) and np.all(off <= -low + foot_contact.FLOOR_SOFTNESS * np.log(4))


def test_contacts_are_low_and_slow_runs():
    T = 60
    soles = np.zeros((T, 4, 3))
    soles[..., 1] = foot_contact.SOLE_FLOOR_LEVELS
    soles[20:40, LEFT_ANKLE, 1] += 2.0                           # lifted
    soles[:, RIGHT_TOE, 0] = np.arange(T) * 1.0                  # 30 u/s: sliding fast, not standing
    soles[30, RIGHT_ANKLE, 1] += 0.4                             # a one-frame blip is closed over
    c = foot_contact.detect_contacts(soles, 30.0)
    assert c[:18, LEFT_ANKLE].all() and not c[21:39, LEFT_ANKLE].any() and c[42:, LEFT_ANKLE].all()
    assert not c[:, RIGHT_TOE].any()
    assert c[:, LEFT_TOE].all()
    assert c[:, RIGHT_ANKLE].all()                               # the blip's gap is closed


def test_given_contacts_are_used_and_checked():
    raw, _ = step_sequence()
    none = np.zeros((raw.shape[0], 4), dtype=bool)
    planted = foot_planting.plant_feet(raw, contacts=none)
    ankle = STANDARD.joints_from_pose(planted.pose)[:, STANDARD.index("左足首")]
    raw_ankle = STANDARD.joints_from_pose(raw)[:, STANDARD.index("左足首")]
    assert np.abs(ankle[:, [0, 2]] - raw_ankle[:, [0, 2]]).max() < 0.02     # nothing held: its own path
    with pytest.raises(ValueError):
        foot_planting.plant_feet(raw, contacts=none[:, :2])


def test_a_gliding_body_is_smoothed_where_no_foot_stands_and_its_pfc_falls(monkeypatch):
    """Both feet glide on the floor too fast to stand (the generated dances' frames without a standing
    sole, what EDGE's PFC counts): the centre's horizontal path is smoothed there, the standing feet
    stay where they stand (≤ 0.01 u), the upper body is untouched, and the PFC falls."""
    from machinedancing.core.evaluation import foot_measures

    raw, glide = glide_sequence()
    soles = foot_contact.sole_points(STANDARD.joints_from_pose(raw))
    glide &= ~foot_contact.detect_contacts(soles, 30.0).any(axis=1)              # no contact
    assert glide.sum() >= 4
    planted = foot_planting.plant_feet(raw)
    assert np.abs(planted.pose[glide][:, [0, 2]] - raw[glide][:, [0, 2]]).max() > 0.05
    joints = STANDARD.joints_from_pose(planted.pose)
    _assert_held_still_and_upper_body_kept(planted, raw)
    pfc = foot_measures.joint_foot_measures(joints, 30.0).pfc
    monkeypatch.setattr(foot_planting, "CENTRE_SMOOTH_FRAMES", 0.0)
    plain = foot_planting.plant_feet(raw, flight=False)
    np.testing.assert_array_equal(plain.pose[:, [0, 2]], raw[:, [0, 2]])
    plain_pfc = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(plain.pose), 30.0).pfc
    assert pfc < 0.7 * plain_pfc, (pfc, plain_pfc)


def test_the_centre_is_smoothed_only_where_no_foot_stands():
    raw, _ = step_sequence()               # the right foot stands throughout
    raw[:, 0] += 0.3 * np.sin(np.arange(raw.shape[0]) / 3.0)
    contacts = foot_planting.plant_feet(raw).contacts
    assert contacts.any(axis=1).all()
    np.testing.assert_array_equal(foot_planting.smooth_centre(raw, contacts), raw)
    free = contacts.copy()
    free[30:50] = False
    smoothed = foot_planting.smooth_centre(raw, free)
    assert np.abs(smoothed[35:45, 0] - raw[35:45, 0]).max() > 0.05
    np.testing.assert_array_equal(smoothed[:13], raw[:13])
    np.testing.assert_array_equal(smoothed[:, 1], raw[:, 1])
    np.testing.assert_array_equal(smoothed[:, 3:], raw[:, 3:])


def test_a_body_that_bounces_with_no_foot_standing_flies_and_its_pfc_is_bounded():
    """Both feet glide too fast to stand while the centre dips at the knees, comes back up and sways
    (accelerating as if a foot pushed it: a generated dance's bounce, what EDGE's PFC counts).  Planted,
    the body flies over those frames: constant horizontal velocity, never accelerating upward, never
    lower than before (no sole through the floor); the standing feet stay held, the upper body is
    untouched, nothing jumps, and the PFC falls to a twentieth of the planting without flight."""
    from machinedancing.core.evaluation import foot_measures

    raw, bounce = bounce_sequence()
    planted = foot_planting.plant_feet(raw)
    free = ~planted.contacts.any(axis=1)
    assert free.sum() >= 10 and not free[~bounce].any()
    a, b = np.flatnonzero(free)[[0, -1]]
    assert np.flatnonzero(free).size == b - a + 1                       # one run
    joints = STANDARD.joints_from_pose(planted.pose)
    centre = joints[:, 0]
    run = centre[a - 1:b + 2]
    np.testing.assert_allclose(np.diff(run[:, [0, 2]], 2, axis=0), 0.0, atol=1e-9)
    assert np.diff(run[:, 1], 2).max() <= 1e-9
    plain = foot_planting.plant_feet(raw, flight=False)
    assert np.all(planted.pose[:, 1] >= plain.pose[:, 1] - 1e-9)
    np.testing.assert_array_equal(planted.pose[~free, :3], plain.pose[~free, :3])
    heights = foot_contact.sole_heights(joints[:, foot_contact.sole_indices()])
    assert heights.min() >= -0.02
    assert heights[free].min(axis=1).max() > 0.5                        # the body in the air, its feet too
    _assert_held_still_and_upper_body_kept(planted, raw)
    raw_step = np.linalg.norm(np.diff(STANDARD.joints_from_pose(raw), axis=0), axis=-1).max()
    assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() <= 1.5 * raw_step
    pfc = foot_measures.joint_foot_measures(joints, 30.0).pfc
    plain_pfc = foot_measures.joint_foot_measures(STANDARD.joints_from_pose(plain.pose), 30.0).pfc
    assert plain_pfc > 0.5 and pfc < 0.05 * plain_pfc, (pfc, plain_pfc)


def _assert_held_still_and_upper_body_kept(planted, raw):
    """Every held sole point of ``planted`` (a PlantedFeet) stays within 0.01 u through its contact;
    every rotation above the legs is ``raw``'s."""
    joints = STANDARD.joints_from_pose(planted.pose)
    for p in range(4):
        point = joints[:, foot_contact.sole_indices()[p]]
        edges = np.diff(np.r_[0, planted.contacts[:, p].astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            assert np.linalg.norm(point[a:b] - point[a], axis=-1).max() <= 0.01, (p, a, b)
    legs = {POSE_ROTATION_BONES.index(n) for n in foot_planting.LEG_BONES}
    for k in set(range(len(POSE_ROTATION_BONES))) - legs:
        np.testing.assert_array_equal(planted.pose[:, pose_rotation_slice(k)], raw[:, pose_rotation_slice(k)])
