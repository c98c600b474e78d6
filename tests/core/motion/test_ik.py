# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD-style CCD IK (core.motion.ik) on the standard leg, with synthetic goals."""
import math

import numpy as np
import pytest

from machinedancing.core.motion import ik, quat
from machinedancing.core.motion.skeleton import STANDARD

HEADS = STANDARD.rest_heads
THIGH, KNEE, ANKLE, TOE = (STANDARD.index(n) for n in ("左足", "左ひざ", "左足首", "左つま先"))
LEG_OFFSETS = np.array([HEADS[KNEE] - HEADS[THIGH], HEADS[ANKLE] - HEADS[KNEE]])
THIGH_LEN, SHIN_LEN = np.linalg.norm(LEG_OFFSETS, axis=1)
LO, HI = ik.KNEE_LIMITS_RAD


def leg_fk(parent_rot, thigh_q, knee_q, root=HEADS[THIGH]):
    """Knee and ankle world positions of the standard left leg, written out independently."""
    w_thigh = quat.multiply(parent_rot, thigh_q)
    knee = root + quat.rotate(w_thigh, LEG_OFFSETS[0])
    ankle = knee + quat.rotate(quat.multiply(w_thigh, knee_q), LEG_OFFSETS[1])
    return knee, ankle


def random_rotations(rng, n, max_angle):
    axis = rng.normal(size=(n, 3))
    return quat.from_axis_angle(axis, rng.uniform(0.0, max_angle, n))


def solve_leg(goal, parent=None, start=None, **kw):
    n = goal.shape[0]
    parent = quat.identity(n) if parent is None else parent
    start = quat.identity((n, 2)) if start is None else start
    root = np.broadcast_to(HEADS[THIGH], (n, 3))
    kw.setdefault("iterations", 40)
    kw.setdefault("unit_angle", 2.0)
    return ik.solve_ccd(root, parent, start, LEG_OFFSETS, goal, hinge=(False, True), **kw)


def reachable_goals(rng, n, parent):
    """Goals made by FK of random legs (thigh up to 100°, knee bent 5°..160° forward)."""
    thigh = random_rotations(rng, n, math.radians(100))
    knee = ik.rotation_x(-rng.uniform(math.radians(5), math.radians(160), n))
    return leg_fk(parent, thigh, knee)[1]


def test_hinge_angle_round_trip_and_twist_extraction():
    theta = np.linspace(-3.0, 3.0, 13)
    np.testing.assert_allclose(ik.hinge_angle_x(ik.rotation_x(theta)), theta, atol=1e-12)
    np.testing.assert_allclose(ik.hinge_angle_x(-ik.rotation_x(theta)), theta, atol=1e-12)  # sign-free
    swing = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), 0.7)
    for twisted in (quat.multiply(ik.rotation_x(np.array(-0.4)), swing),
                    quat.multiply(swing, ik.rotation_x(np.array(-0.4)))):
        assert ik.hinge_angle_x(twisted) == pytest.approx(-0.4, abs=1e-12)   # swing-twist about X
    assert ik.hinge_angle_x(swing) == pytest.approx(0.0, abs=1e-12)


def test_negative_knee_angle_moves_the_foot_behind_the_knee():
    """Raw MMD coordinates: the model faces -Z, so a forward knee bend puts the foot at +Z."""
    parent = quat.identity(1)
    straight = leg_fk(parent, quat.identity(1), ik.rotation_x(np.zeros(1)))[1][0]
    for deg in (-0.5, -10, -45, -90, -135, -150):
        knee, ankle = leg_fk(parent, quat.identity(1), ik.rotation_x(np.radians([deg])))
        assert ankle[0, 2] > straight[2], deg                       # behind the straight-leg foot
    knee, ankle = leg_fk(parent, quat.identity(1), ik.rotation_x(np.radians([-90.0])))
    assert ankle[0, 2] - knee[0, 2] > 0.95 * SHIN_LEN                # shin points straight back
    _, ankle = leg_fk(parent, quat.identity(1), ik.rotation_x(np.radians([90.0])))
    assert ankle[0, 2] < straight[2] - 4.0                           # the other sign: backwards knee


@pytest.mark.parametrize("hinge_step", ["reach", "aim"])
def test_reachable_goals_are_met(hinge_step):
    rng = np.random.default_rng(1)
    n = 400
    parent = random_rotations(rng, n, math.radians(40))              # a tilted pelvis
    goal = reachable_goals(rng, n, parent)
    start = np.stack([random_rotations(rng, n, math.radians(20)), quat.identity(n)], axis=1)
    iterations = 40 if hinge_step == "reach" else 400
    res = solve_leg(goal, parent, start, iterations=iterations, hinge_step=hinge_step)
    knee, ankle = leg_fk(parent, res.rotations[:, 0], res.rotations[:, 1])
    err = np.linalg.norm(ankle - goal, axis=1)
    np.testing.assert_allclose(res.error, err, atol=1e-9)            # reported error is the real one
    np.testing.assert_allclose(res.effector, ankle, atol=1e-9)
    if hinge_step == "reach":
        assert err.max() < 1e-6
        assert res.sweeps.max() <= 3                                 # early exit once converged
    else:
        assert np.median(err) < 1e-3 and np.mean(err < 1e-3) > 0.95


def test_reach_step_is_exact_in_one_sweep_and_keeps_a_solved_start():
    rng = np.random.default_rng(2)
    n = 200
    parent = quat.identity(n)
    thigh = random_rotations(rng, n, math.radians(80))
    knee = ik.rotation_x(-rng.uniform(0.2, 2.5, n))
    goal = leg_fk(parent, thigh, knee)[1]
    res = solve_leg(goal, start=np.stack([thigh, knee], axis=1))
    # the start already reaches the goal: nothing moves
    np.testing.assert_allclose(quat.angle_between(res.rotations[:, 0], thigh), 0.0, atol=1e-6)
    np.testing.assert_allclose(ik.hinge_angle_x(res.rotations[:, 1]), ik.hinge_angle_x(knee), atol=1e-6)
    assert np.all(res.sweeps == 1)


def test_the_keyed_start_decides_the_knee_direction():
    """Same goal, two keyed thigh twists: both reach it, with the knee pointing differently."""
    goal = np.array([[0.7, 3.0, -1.0]] * 2)
    twist = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.6]))
    res = solve_leg(goal, start=np.stack([twist, quat.identity(2)], axis=1))
    assert res.error.max() < 1e-6
    knee, _ = leg_fk(quat.identity(2), res.rotations[:, 0], res.rotations[:, 1])
    assert np.linalg.norm(knee[0] - knee[1]) > 1.0
    assert knee[0, 2] < HEADS[THIGH, 2] - 1.0                         # knee forward (-Z) for the untwisted start


@pytest.mark.parametrize("hinge_step", ["reach", "aim"])
def test_unreachable_goal_gives_a_straight_leg_aimed_at_it(hinge_step):
    rng = np.random.default_rng(3)
    n = 50
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    goal = HEADS[THIGH] + direction * rng.uniform(10.0, 20.0, (n, 1))
    res = solve_leg(goal, iterations=200, hinge_step=hinge_step)
    theta = ik.hinge_angle_x(res.rotations[:, 1])
    np.testing.assert_allclose(theta, HI, atol=1e-6)                 # as straight as the knee allows
    _, ankle = leg_fk(quat.identity(n), res.rotations[:, 0], res.rotations[:, 1])
    to_goal = goal - HEADS[THIGH]
    to_ankle = ankle - HEADS[THIGH]
    cos = np.sum(to_goal * to_ankle, 1) / np.linalg.norm(to_goal, axis=1) / np.linalg.norm(to_ankle, axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 1e-3
    assert np.all(res.sweeps < 200)                                  # stops once it no longer improves


def test_goal_too_close_folds_the_knee_as_far_as_it_goes():
    goal = np.array([HEADS[THIGH] + np.array([0.0, -0.05, 0.0])])
    res = solve_leg(goal)
    theta = ik.hinge_angle_x(res.rotations[:, 1])[0]
    assert theta < LO + 0.02                                          # (nearly) fully folded
    grid = np.linspace(LO, HI, 20001)
    _, ankles = leg_fk(quat.identity(grid.size), quat.identity(grid.size), ik.rotation_x(grid))
    closest = np.abs(np.linalg.norm(ankles - HEADS[THIGH], axis=1) - 0.05).min()
    assert res.error[0] == pytest.approx(closest, abs=1e-4)          # as close as the knee allows


@pytest.mark.parametrize("hinge_step", ["reach", "aim"])
def test_knee_never_bends_backwards(hinge_step):
    rng = np.random.default_rng(4)
    n = 500
    goal = HEADS[THIGH] + rng.normal(size=(n, 3)) * 5.0              # anywhere, reachable or not
    start = np.stack([random_rotations(rng, n, math.pi), random_rotations(rng, n, math.pi)], axis=1)
    res = solve_leg(goal, start=start, hinge_step=hinge_step)
    knee = res.rotations[:, 1]
    np.testing.assert_allclose(knee[:, 1:3], 0.0, atol=1e-12)        # about local X only
    theta = ik.hinge_angle_x(knee)
    assert theta.min() >= LO - 1e-9 and theta.max() <= HI + 1e-9


def test_step_angles_are_capped_by_unit_angle_times_link_rank():
    goal = np.array([[0.5, 4.0, -3.0]])
    unit = 0.05
    res = solve_leg(goal, iterations=1, unit_angle=unit)
    # knee (first link from the effector): |Δθ| <= unit from its start, clamped to -0.5°
    assert abs(ik.hinge_angle_x(res.rotations[:, 1])[0] - HI) <= unit + 1e-9
    # thigh (second from the effector): turned by at most 2 * unit
    assert quat.angle(res.rotations[:, 0])[0] <= 2 * unit + 1e-9
    assert quat.angle(res.rotations[:, 0])[0] > 1.9 * unit           # and the cap did bind
    assert res.error[0] > 1.0                                        # so one sweep is not enough


def test_aim_step_stalls_on_a_straight_crouch_where_reach_does_not():
    """A crouch keyed by lowering the hip 0.35 above an unchanged foot goal (goal straight below):
    the reference players' knee step barely moves a straight knee; the reach step solves it."""
    hip_low = (HEADS[THIGH] + np.array([0.0, -0.35, 0.0]))[None]
    goal = HEADS[ANKLE][None]
    runs = {step: ik.solve_ccd(hip_low, quat.identity(1), quat.identity((1, 2)), LEG_OFFSETS, goal,
                               iterations=40, unit_angle=2.0, hinge=(False, True), hinge_step=step)
            for step in ("reach", "aim")}
    assert runs["reach"].error[0] < 1e-6
    assert ik.hinge_angle_x(runs["reach"].rotations[:, 1])[0] < math.radians(-20)
    assert runs["aim"].error[0] > 0.1


def test_single_free_link_toe_chain_aims_in_one_sweep():
    rng = np.random.default_rng(5)
    n = 100
    toe_offset = (HEADS[TOE] - HEADS[ANKLE])[None]
    ankle_rot = random_rotations(rng, n, math.pi)
    goal = HEADS[ANKLE] + quat.rotate(ankle_rot, toe_offset[0])      # on the toe's sphere
    start = random_rotations(rng, n, 0.5)[:, None]
    res = ik.solve_ccd(np.broadcast_to(HEADS[ANKLE], (n, 3)), quat.identity(n), start, toe_offset, goal,
                       iterations=3, unit_angle=4.0)
    assert res.error.max() < 1e-9
    assert np.all(res.sweeps <= 2)
    # the turn is the shortest arc from the keyed start: the toe's twist axis keeps the start's twist
    step = quat.multiply(quat.conjugate(start[:, 0]), res.rotations[:, 0])
    axis, _ = quat.to_axis_angle(step)
    start_toe = quat.rotate(start[:, 0], toe_offset[0])
    local_toe = quat.rotate(quat.conjugate(start[:, 0]), start_toe)
    np.testing.assert_allclose(np.sum(axis * local_toe, 1), 0.0, atol=1e-6)  # axis ⟂ toe direction


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        solve_leg(np.zeros((1, 3)), hinge_step="exact")
    with pytest.raises(ValueError):
        ik.solve_ccd(np.zeros((1, 3)), quat.identity(1), quat.identity((1, 2)), np.zeros((3, 3)),
                     np.zeros((1, 3)), iterations=1, unit_angle=1.0)
