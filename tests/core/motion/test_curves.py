# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD bezier interpolation and track sampling, against hand-computed values."""
import numpy as np
import pytest
from scipy.optimize import brentq

from machinedancing.core.motion import curves, quat, vmd, vmd_file

LINEAR = (20, 20, 107, 107)


def bernstein(s, p1, p2):
    """Cubic bezier coordinate with ends 0 and 1 and control values p1, p2, at parameter s."""
    return 3 * p1 * s * (1 - s) ** 2 + 3 * p2 * s ** 2 * (1 - s) + s ** 3


# ---------------------------------------------------------------------------- the curve

def test_default_curve_is_linear():
    u = np.linspace(0.0, 1.0, 101)
    np.testing.assert_array_equal(curves.bezier_ease(u, LINEAR), u)
    # any curve with x1 == y1 and x2 == y2 is the identity too, and so is a straight one not on it
    np.testing.assert_array_equal(curves.bezier_ease(u, (64, 64, 10, 10)), u)
    np.testing.assert_allclose(curves.bezier_ease(u, (0, 0, 127, 127)), u, atol=1e-12)


def test_ease_in_curve_at_hand_computed_points():
    # control (1, 0), (1, 1): x(s) = 1 - (1 - s)^3, y(s) = 3 s^2 - 2 s^3
    ease_in = (127, 0, 127, 127)
    assert curves.bezier_ease(7 / 8, ease_in) == pytest.approx(0.5, abs=1e-9)          # s = 1/2
    assert curves.bezier_ease(26 / 27, ease_in) == pytest.approx(20 / 27, abs=1e-9)    # s = 2/3
    assert curves.bezier_ease(0.0, ease_in) == 0.0 and curves.bezier_ease(1.0, ease_in) == 1.0
    u = np.linspace(0, 1, 201)
    s = 1.0 - (1.0 - u) ** (1.0 / 3.0)
    np.testing.assert_allclose(curves.bezier_ease(u, ease_in), 3 * s ** 2 - 2 * s ** 3, atol=1e-9)
    assert np.all(curves.bezier_ease(u[1:-1], ease_in) < u[1:-1])        # slow start


def test_ease_out_curve_with_a_flat_start_in_x():
    # control (0, 1), (0, 1): x(s) = s^3 (dx/ds = 0 at s = 0), y(s) = 1 - (1 - s)^3
    ease_out = (0, 127, 0, 127)
    assert curves.bezier_ease(1 / 8, ease_out) == pytest.approx(7 / 8, abs=1e-9)
    u = np.linspace(0, 1, 201)
    np.testing.assert_allclose(curves.bezier_ease(u, ease_out), 1 - (1 - np.cbrt(u)) ** 3, atol=1e-8)


def test_random_curves_are_solved_to_1e_7():
    rng = np.random.default_rng(0)
    control = rng.integers(0, 128, size=(20000, 4))
    s = rng.random(20000)
    c = control / 127.0
    x = bernstein(s, c[:, 0], c[:, 2])
    y = bernstein(s, c[:, 1], c[:, 3])
    # points (x, y) on random curves, computed forwards from s: the solver must find y from x
    got = curves.bezier_ease(x, control)
    assert np.max(np.abs(got - y)) < 1e-7
    assert got.shape == (20000,)


def test_ease_broadcasts_and_clips():
    u = np.array([[0.2, 0.4], [0.6, 0.8]])
    out = curves.bezier_ease(u, np.array([127, 0, 127, 127]))
    assert out.shape == (2, 2)
    np.testing.assert_allclose(curves.bezier_ease(np.array([-0.5, 1.5]), LINEAR), [0.0, 1.0])
    np.testing.assert_allclose(curves.bezier_ease(0.3, (200, 200, 255, 255)),
                               curves.bezier_ease(0.3, (127, 127, 127, 127)))


def test_bezier_parameter_solves_the_curves_x():
    rng = np.random.default_rng(4)
    s = rng.random(20000)
    x1, x2 = rng.random(20000), rng.random(20000)
    x1[:500], x2[:500] = 0.0, 0.0            # flat start (dx/ds = 0 at s = 0)
    x1[500:1000], x2[500:1000] = 1.0, 1.0    # flat end
    u = bernstein(s, x1, x2)
    got = curves.bezier_parameter(u, x1, x2)
    assert got.shape == (20000,)
    assert np.max(np.abs(bernstein(got, x1, x2) - u)) < 1e-11
    slope = 3 * x1 * (1 - s) ** 2 + 6 * (x2 - x1) * s * (1 - s) + 3 * (1 - x2) * s ** 2
    well_posed = slope > 0.05
    assert np.max(np.abs(got - s)[well_posed]) < 1e-10
    # against a plain root finder on a few curves, and the ends
    for u_, a, b in ((0.3, 0.9, 0.1), (0.8, 0.0, 1.0), (0.05, 1.0, 1.0)):
        want = brentq(lambda t: bernstein(t, a, b) - u_, 0.0, 1.0, xtol=1e-15)
        assert curves.bezier_parameter(u_, a, b) == pytest.approx(want, abs=1e-10)
    np.testing.assert_array_equal(curves.bezier_parameter([0.0, 1.0], 0.7, 0.2), [0.0, 1.0])


def test_bezier_parameter_broadcasts_clips_and_is_the_identity_on_the_straight_curve():
    u = np.linspace(0.0, 1.0, 101)
    np.testing.assert_array_equal(curves.bezier_parameter(u, 1 / 3, 2 / 3), u)
    grid = curves.bezier_parameter(u[:, None], np.array([0.1, 0.5, 0.9]), 0.5)
    assert grid.shape == (101, 3)
    np.testing.assert_array_equal(grid[:, 1], curves.bezier_parameter(u, 0.5, 0.5))
    np.testing.assert_array_equal(curves.bezier_parameter([-1.0, 2.0], 0.2, 0.8), [0.0, 1.0])
    np.testing.assert_array_equal(curves.bezier_parameter(0.4, 1.7, -0.3), curves.bezier_parameter(0.4, 1.0, 0.0))


def test_ease_is_the_curves_y_at_the_solved_parameter():
    rng = np.random.default_rng(5)
    control = rng.integers(0, 128, size=(5000, 4))
    u = rng.random(5000)
    c = control / 127.0
    s = curves.bezier_parameter(u, c[:, 0], c[:, 2])
    np.testing.assert_allclose(curves.bezier_ease(u, control), bernstein(s, c[:, 1], c[:, 3]), rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------- tracks

def _z_rotation(deg):
    return quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(np.asarray(deg, dtype=float)))


def _track(frames, locations, angles_deg, curves_per_key=None, name="ボーン"):
    k = len(frames)
    interp = np.full((k, 4, 4), LINEAR, dtype=np.uint8) if curves_per_key is None else np.asarray(
        curves_per_key, dtype=np.uint8)
    return vmd.BoneTrack(name, np.asarray(frames), np.asarray(locations, dtype=float),
                         _z_rotation(angles_deg), interp)


def test_linear_segment_interpolates_and_slerps():
    track = _track([0, 10], [[0, 0, 0], [10, -20, 5]], [0, 90])
    loc, rot = curves.sample_track(track, np.array([0, 2.5, 5, 10]))
    np.testing.assert_allclose(loc, [[0, 0, 0], [2.5, -5, 1.25], [5, -10, 2.5], [10, -20, 5]], atol=1e-12)
    # slerp about a fixed axis: the angle moves linearly
    np.testing.assert_allclose(rot, _z_rotation([0, 22.5, 45, 90]), atol=1e-12)


def test_hold_before_first_and_after_last_key():
    track = _track([5, 15], [[1, 2, 3], [4, 5, 6]], [10, 50])
    loc, rot = curves.sample_track(track, np.array([-3.0, 0.0, 4.99, 15.0, 16.5, 1e6]))
    np.testing.assert_allclose(loc, [[1, 2, 3]] * 3 + [[4, 5, 6]] * 3)
    np.testing.assert_allclose(rot, _z_rotation([10] * 3 + [50] * 3), atol=1e-12)


def test_single_key_is_constant():
    track = _track([7], [[1, -1, 2]], [30])
    loc, rot = curves.sample_track(track, np.linspace(-10, 50, 13))
    np.testing.assert_allclose(loc, np.tile([1, -1, 2], (13, 1)))
    np.testing.assert_allclose(rot, np.tile(_z_rotation(30), (13, 1)), atol=1e-12)


def test_each_channel_uses_its_own_curve_from_the_later_key():
    ease_in = (127, 0, 127, 127)            # y(7/8) = 1/2
    ease_out = (0, 127, 0, 127)             # y(1/8) = 7/8
    key1 = [ease_in, LINEAR, ease_out, ease_in]          # X, Y, Z, rotation of segment 0 -> 8
    key2 = [LINEAR, LINEAR, LINEAR, LINEAR]              # segment 8 -> 16 is linear
    track = _track([0, 8, 16], [[0, 0, 0], [8, 8, 8], [16, 16, 16]], [0, 80, 160],
                   curves_per_key=[[LINEAR] * 4, key1, key2])
    loc, rot = curves.sample_track(track, np.array([7.0, 1.0, 15.0]))
    np.testing.assert_allclose(loc[0, :2], [8 * 0.5, 7.0], atol=1e-8)          # X eased-in, Y linear
    np.testing.assert_allclose(loc[1, 2], 8 * 7 / 8, atol=1e-8)                 # Z eased-out at u = 1/8
    np.testing.assert_allclose(rot[0], _z_rotation(80 * 0.5), atol=1e-8)         # rotation eased-in
    np.testing.assert_allclose(loc[2], [15, 15, 15], atol=1e-12)                 # next segment linear
    np.testing.assert_allclose(rot[2], _z_rotation(150), atol=1e-12)


def test_rotation_takes_the_shorter_arc_and_is_unit():
    a = _z_rotation(10)
    b = -_z_rotation(70)                                  # same rotation, opposite sign
    track = vmd.BoneTrack("b", np.array([0, 6]), np.zeros((2, 3)), np.stack([a, b]),
                          np.full((2, 4, 4), LINEAR, dtype=np.uint8))
    _, rot = curves.sample_track(track, np.array([3.0]))
    assert quat.angle_between(rot[0], _z_rotation(40)) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0)


def test_sample_tracks_matches_single_tracks_and_rests_missing_bones():
    rng = np.random.default_rng(3)
    tracks = []
    for b in range(4):
        k = 3 + b
        frames = np.sort(rng.choice(60, size=k, replace=False))
        tracks.append(vmd.BoneTrack(f"b{b}", frames, rng.normal(size=(k, 3)), quat.normalize(rng.normal(size=(k, 4))),
                                    rng.integers(0, 128, size=(k, 4, 4)).astype(np.uint8)))
    frames = rng.uniform(-5, 65, size=40)
    loc, rot = curves.sample_tracks([tracks[0], None, tracks[1], tracks[2], tracks[3]], frames)
    assert loc.shape == (40, 5, 3) and rot.shape == (40, 5, 4)
    np.testing.assert_array_equal(loc[:, 1], 0.0)
    np.testing.assert_array_equal(rot[:, 1], np.tile([0, 0, 0, 1.0], (40, 1)))
    for col, t in zip((0, 2, 3, 4), tracks):
        l1, r1 = curves.sample_track(t, frames)
        np.testing.assert_allclose(loc[:, col], l1, atol=1e-12)
        np.testing.assert_allclose(rot[:, col], r1, atol=1e-12)


def test_bone_major_sampling_gives_the_same_samples_and_only_the_locations_asked_for():
    """sample_tracks_by_bone: sample_tracks' values bone-major, bit for bit, the locations of the
    bones not ``located`` zero (and the others' unchanged by which bones are located)."""
    rng = np.random.default_rng(8)
    tracks = [None]
    for b in range(5):
        k = 2 + 3 * b
        frames = np.sort(rng.choice(80, size=k, replace=False))
        tracks.append(vmd.BoneTrack(f"b{b}", frames, rng.normal(size=(k, 3)), quat.normalize(rng.normal(size=(k, 4))),
                                    rng.integers(0, 128, size=(k, 4, 4)).astype(np.uint8)))
    frames = np.concatenate([np.arange(-3.0, 84.0), rng.uniform(0, 80, size=30)])
    loc, rot = curves.sample_tracks(tracks, frames)
    located = np.array([True, False, True, False, False, True])
    by_loc, by_rot = curves.sample_tracks_by_bone(tracks, frames, located=located)
    assert by_loc.shape == (6, frames.shape[0], 3) and by_rot.shape == (6, frames.shape[0], 4)
    np.testing.assert_array_equal(by_rot, rot.transpose(1, 0, 2))
    np.testing.assert_array_equal(by_loc[located], loc.transpose(1, 0, 2)[located])
    np.testing.assert_array_equal(by_loc[~located], 0.0)
    assert np.abs(loc[:, [3, 4]]).max() > 0.1          # the bones not located do move


def test_sampling_equals_a_scalar_reference_at_fractional_frames():
    """Each sample checked against the definition (locate segment, ease per channel, slerp)."""
    rng = np.random.default_rng(4)
    k = 8
    frames = np.sort(rng.choice(100, size=k, replace=False))
    track = vmd.BoneTrack("t", frames, rng.normal(size=(k, 3)), quat.normalize(rng.normal(size=(k, 4))),
                          rng.integers(0, 128, size=(k, 4, 4)).astype(np.uint8))
    query = rng.uniform(frames[0], frames[-1], size=60)
    loc, rot = curves.sample_track(track, query)
    for i, f in enumerate(query):
        j = np.searchsorted(frames, f, side="right")          # segment j-1 -> j
        u = (f - frames[j - 1]) / (frames[j] - frames[j - 1])
        c = track.interpolation[j] / 127.0
        eased = []
        for ch in range(4):                                   # Bx(s) = u by Brent's method, then By(s)
            s = brentq(lambda v: bernstein(v, c[ch, 0], c[ch, 2]) - u, 0.0, 1.0, xtol=1e-14)
            eased.append(bernstein(s, c[ch, 1], c[ch, 3]))
        eased = np.array(eased)
        expect_loc = track.locations[j - 1] + (track.locations[j] - track.locations[j - 1]) * eased[:3]
        np.testing.assert_allclose(loc[i], expect_loc, atol=1e-7)
        qa, qb = track.rotations[j - 1], quat.align_to(track.rotations[j], track.rotations[j - 1])
        theta = np.arccos(np.clip(np.dot(qa, qb), -1, 1))
        expect_rot = (np.sin((1 - eased[3]) * theta) * qa + np.sin(eased[3] * theta) * qb) / np.sin(theta)
        assert quat.angle_between(rot[i], expect_rot) < 1e-6
        np.testing.assert_allclose(rot[i], quat.slerp(track.rotations[j - 1], track.rotations[j], eased[3]),
                                   atol=1e-7)


def test_real_dance_samples_its_own_keys(shared_mmd):
    tracks = vmd_file.read_vmd(shared_mmd / "wavefile_v2.vmd").bone_tracks()
    names = [n for n in ("センター", "上半身", "左足ＩＫ", "右腕") if n in tracks]
    assert len(names) == 4
    for name in names:
        t = tracks[name]
        loc, rot = curves.sample_track(t, t.frames.astype(float))
        np.testing.assert_allclose(loc, t.locations, atol=1e-12)
        assert np.max(quat.angle_between(rot, quat.normalize(t.rotations))) < 1e-6


def test_morph_track_is_linear_and_held():
    m = vmd.MorphTrack("あ", np.array([10, 20]), np.array([0.0, 1.0]))
    np.testing.assert_allclose(curves.sample_morph_track(m, [0, 10, 15, 20, 30]), [0, 0, 0.5, 1, 1])
    np.testing.assert_array_equal(curves.sample_morph_track(None, [0, 1]), [0, 0])
