# SPDX-License-Identifier: GPL-3.0-or-later
"""Key reduction: known bezier segments are recovered, awkward motion stays within tolerance,
keys prefer beats, and a reduced VMD plays back the dense dance through the project's reader."""
import numpy as np
import pytest

from machinedancing.core.motion import bake, curves, dance_keys, keyreduce, quat, vmd, vmd_file
from machinedancing.core.music import beats
from machinedancing.core.motion.keyfit import bezier_y
from machinedancing.core.motion.keyreduce import Tolerance, TrackSamples
from machinedancing.core.motion.skeleton import POSE_BONES, POSE_ROTATION_BONES, STANDARD

ROT = [slice(3 + 4 * k, 7 + 4 * k) for k in range(len(POSE_ROTATION_BONES))]


def _angles_deg(a, b):
    return np.degrees(quat.angle_between(quat.normalize(a), quat.normalize(b)))


def _played(reduced, tracks):
    """What MMD plays from the reduced keys of ``tracks`` (TrackSamples with the dense values)."""
    out = []
    T = reduced.n_frames
    for t, frames, cv, rot in zip(tracks, reduced.frames, reduced.curves, reduced.rotations):
        assert (rot is None) == (t.rotations is None)
        track = vmd.BoneTrack.linear(t.name, frames,
                                     None if t.locations is None else t.locations[frames], rot)
        track.interpolation = cv
        out.append(curves.sample_track(track, np.arange(T, dtype=float)))
    return out


def _check_within(reduced, tracks, tol: Tolerance):
    for t, (loc, rot) in zip(tracks, _played(reduced, tracks)):
        if t.rotations is not None:
            assert _angles_deg(rot, t.rotations).max() <= tol.rotation_deg * (1 + 1e-6), t.name
        if t.locations is not None:
            assert np.linalg.norm(loc - t.locations, axis=-1).max() <= tol.position * (1 + 1e-6), t.name


def _mmd_curves(rng, K):
    """(K, 4) random curves as MMD's curve editor makes them: any y, the two handles not crossing
    (x1 <= x2)."""
    x = np.sort(rng.integers(5, 123, size=(K, 2)), axis=1)
    y = rng.integers(0, 128, size=(K, 2))
    return np.stack([x[:, 0], y[:, 0], x[:, 1], y[:, 1]], axis=-1).astype(np.uint8)


def _known_motion(tmp_path, seed=0, T=241):
    """A VMD with keys at known frames, each segment a turn about a new axis with a random MMD curve,
    and a centre moving with random per-channel curves; written, read back and baked (FK)."""
    rng = np.random.default_rng(seed)
    frames = np.unique(np.concatenate([[0], np.cumsum(rng.integers(8, 16, size=40))]))
    frames = frames[frames < T - 1]
    frames = np.append(frames, T - 1)
    K = frames.shape[0]
    q = [np.array([0.0, 0.0, 0.0, 1.0])]
    for _ in range(K - 1):       # every segment turns 10-20° about an axis of its own
        step = quat.from_axis_angle(rng.normal(size=3), np.radians(rng.uniform(10, 20)))
        q.append(quat.multiply(q[-1], step))
    rot_curves = np.broadcast_to(np.array([20, 20, 107, 107], dtype=np.uint8), (K, 4, 4)).copy()
    rot_curves[:, 3] = _mmd_curves(rng, K)
    arm = vmd.BoneTrack.linear("左腕", frames, rotations=np.array(q))
    arm.interpolation = rot_curves
    loc = np.cumsum(rng.choice([-1.0, 1.0], size=(K, 3)) * rng.uniform(0.5, 2.0, size=(K, 3)), axis=0)
    centre = vmd.BoneTrack.linear("センター", frames, locations=loc)
    centre.interpolation = np.stack([_mmd_curves(rng, K) for _ in range(4)], axis=1)
    path = tmp_path / "known.vmd"
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks([centre, arm], ik_enabled={"左足ＩＫ": False, "右足ＩＫ": False}),
                  path)
    motion = vmd_file.read_vmd(path)
    pose = np.asarray(bake.bake_motion(motion, frames=np.arange(T, dtype=float)).pose, dtype=float)
    return pose, frames, motion.bone_tracks()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_known_bezier_segments_are_recovered_within_a_tenth_of_a_degree(tmp_path, seed):
    pose, frames, original = _known_motion(tmp_path, seed=seed)
    tol = Tolerance(rotation_deg=0.1, position=0.01)
    arm = POSE_ROTATION_BONES.index("左腕")
    tracks = [TrackSamples("センター", locations=pose[:, :3]), TrackSamples("左腕", rotations=pose[:, ROT[arm]])]
    reduced = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=tol)
    _check_within(reduced, tracks, tol)
    # the keys are the file's (every segment turns about a new axis, so none can go) ...
    np.testing.assert_array_equal(reduced.frames[1], frames)
    # ... and so are the curves: the eased parameter of each rotation segment within 0.1° of the file's
    file_curves = original["左腕"].interpolation[:, 3] / 127.0
    got_curves = reduced.curves[1][:, 3] / 127.0
    q = quat.normalize(pose[frames][:, ROT[arm]])
    turn = np.degrees(quat.angle_between(q[1:], q[:-1]))
    for k in range(1, frames.shape[0]):
        u = np.arange(1, frames[k] - frames[k - 1]) / (frames[k] - frames[k - 1])   # at every frame
        e_file = bezier_y(curves.bezier_parameter(u, file_curves[k, 0], file_curves[k, 2]), file_curves[k, 1],
                          file_curves[k, 3])
        e_got = bezier_y(curves.bezier_parameter(u, got_curves[k, 0], got_curves[k, 2]), got_curves[k, 1],
                         got_curves[k, 3])
        assert np.abs(e_got - e_file).max() * turn[k - 1] <= 0.1 + 1e-6, k
    # the centre (0.01 units, 0.8 mm): the file's keys, at most (a channel may need fewer)
    assert set(reduced.frames[0]) <= set(frames)


def _awkward_pose(T=300):
    """Holds, a step, a fast accent, sign flips and a jump of the centre, on top of a smooth dance."""
    rng = np.random.default_rng(3)
    t = np.arange(T)
    pose = np.zeros((T, 79))
    pose[:, 0] = 2.0 * np.sin(t / 25.0)
    pose[:, 1] = np.where(t < 200, 0.0, -1.5)                  # the centre drops in one frame
    for k in range(19):
        axis = rng.normal(size=3)
        pose[:, ROT[k]] = quat.from_axis_angle(np.broadcast_to(axis, (T, 3)), 0.4 * np.sin(t / rng.uniform(8, 30)))
    head = POSE_ROTATION_BONES.index("頭")
    pose[:, ROT[head]] = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.9 * np.exp(-0.5 * ((t - 150) / 1.5) ** 2))
    elbow = POSE_ROTATION_BONES.index("右ひじ")
    pose[:, ROT[elbow]] = quat.from_axis_angle(np.array([0.0, 1.0, 0.2]), np.where(t < 120, 0.1, 1.4))
    neck = POSE_ROTATION_BONES.index("首")
    pose[:, ROT[neck]] = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.full(T, 0.3))     # holds still
    arm = POSE_ROTATION_BONES.index("左腕")
    pose[50:250, ROT[arm]] = pose[50, ROT[arm]]                                               # a long hold
    pose[1::3, 3:] *= -1.0                                                                    # sign flips
    return pose


def test_step_hold_accent_and_sign_flips_stay_within_tolerance():
    pose = _awkward_pose()
    tracks = dance_keys.pose_tracks(pose)
    tol = Tolerance()
    reduced = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=tol)
    _check_within(reduced, tracks, tol)
    assert reduced.max_rotation_error_deg <= 1.0 and reduced.max_position_error <= 0.02
    keys = dict(zip(reduced.names, reduced.frames))
    assert keys["首"].tolist() == [0]                                   # still: one key
    assert np.sum((keys["左腕"] > 55) & (keys["左腕"] < 245)) <= 2      # the hold needs no keys inside
    assert {119, 120} <= set(keys["右ひじ"].tolist())                   # the step: a key on each side
    assert np.sum(np.abs(keys["頭"] - 150) <= 6) >= 3                   # the accent keeps its shape
    assert {199, 200} <= set(keys["センター"].tolist())
    assert reduced.keys_per_bone_per_second() < 6.0


def test_keys_prefer_beats_and_half_beats():
    pose = _awkward_pose()
    grid = beats.BeatGrid.from_bpm(128.0, 0.1, pose.shape[0] / 30.0)
    preferred = keyreduce.preferred_frames(grid, pose.shape[0], 30.0)
    free = keyreduce.reduce_tracks(dance_keys.pose_tracks(pose), fps=30.0)
    on_beats = dance_keys.reduce_pose(pose, fps=30.0, grid=grid)
    _check_within(on_beats, dance_keys.pose_tracks(pose), Tolerance())
    inner = np.concatenate([f[(f > 0) & (f < pose.shape[0] - 1)] for f in free.frames])
    share_free = np.mean(preferred[inner])
    assert on_beats.preferred_fraction > max(0.5, 2 * share_free)
    assert on_beats.key_count <= 1.25 * free.key_count


def test_preferred_frames_are_the_beats_and_half_beats():
    grid = beats.BeatGrid(np.arange(12) * 0.5 + 0.5, np.arange(12) * 0.25)      # 120 BPM from 0.5 s
    mask = keyreduce.preferred_frames(grid, 70, 30.0, time_offset=0.1)
    # beats at 0.5, 1.0, ... and half-beats at 0.75, 1.25, ... s, minus the 0.1 s offset, at 30 fps
    assert np.flatnonzero(mask).tolist() == [12, 20, 27, 35, 42, 50, 57, 65]    # frames 0..69


def test_reduced_vmd_written_and_read_back_plays_the_dense_dance(tmp_path):
    """Write the reduced dance with the project's writer, read it with its reader, bake it: the dense
    dance within tolerance; the interpolation bytes are 0..127 in the layout MMD writes."""
    pose = _awkward_pose()
    T = pose.shape[0]
    reduced = dance_keys.reduce_pose(pose, fps=30.0)
    tracks = dance_keys.reduced_bone_tracks(reduced, pose)
    path = tmp_path / "reduced.vmd"
    ik_off = {c.ik_bone: False for c in STANDARD.ik_chains}
    vmd_file.write_vmd(vmd.VmdMotion.from_bone_tracks(tracks, ik_enabled=ik_off), path)
    motion = vmd_file.read_vmd(path)
    baked = np.asarray(bake.bake_motion(motion, frames=np.arange(T, dtype=float)).pose, dtype=float)
    assert np.linalg.norm(baked[:, :3] - pose[:, :3], axis=-1).max() <= 0.02 + 1e-5      # float32 keys
    for k in range(19):
        assert _angles_deg(baked[:, ROT[k]], pose[:, ROT[k]]).max() <= 1.0 + 1e-3, POSE_ROTATION_BONES[k]
    blocks = motion.bones["interpolation"].reshape(-1, 4, 16).astype(int)
    assert blocks.max() <= 127
    # row 0: X_x1 Y_x1 Z_x1 R_x1  X_y1 .. R_y1  X_x2 .. R_x2  X_y2 .. R_y2; rows 1-3 the same shifted left
    for r in range(1, 4):
        np.testing.assert_array_equal(blocks[:, r, :16 - r], blocks[:, 0, r:])
        assert np.all(blocks[:, r, 16 - r:] == 0)
    got = vmd.curves_from_blocks(motion.bones["interpolation"])
    want = np.concatenate([t.interpolation for t in tracks])
    np.testing.assert_array_equal(got[:, [0, 1, 3]], want[:, [0, 1, 3]])
    flag = (want[:, 2, 0] == 99) & (want[:, 3, 0] == 15)        # MMD 9's physics flag pair is not written
    np.testing.assert_array_equal(got[~flag, 2], want[~flag, 2])
    assert set(motion.bone_names()) == set(POSE_BONES)


def _cone(T=240, opening_deg=40.0, turns=5.0):
    """(T, 4) a bone sweeping a cone: turned ``opening_deg`` about a horizontal axis that goes round
    (on the rotation sphere, a circle about the identity: it bends evenly, never straight)."""
    phase = 2.0 * np.pi * turns * np.arange(T) / T
    axis = np.stack([np.cos(phase), np.sin(phase), np.zeros(T)], axis=-1)
    return quat.from_axis_angle(axis, np.full(T, np.radians(opening_deg)))


def test_keys_move_off_a_bending_path_within_the_tolerance_and_save_keys(monkeypatch):
    """Rotation keys sit outside a smooth bend (not on it), never farther than the tolerance
    allows, so fewer keys hold the same tolerance; corners between straight turns stay put."""
    from machinedancing.core.motion import keysegments

    q = _cone()
    tracks = [TrackSamples("左腕", rotations=q)]
    tol = Tolerance()
    reduced = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=tol)
    _check_within(reduced, tracks, tol)
    frames, keys = reduced.frames[0], reduced.rotations[0]
    off = _angles_deg(keys, q[frames])
    inner = (frames >= keysegments.BEND_LAG) & (frames < q.shape[0] - keysegments.BEND_LAG)
    assert off[inner].min() > 0.1 and off.max() <= keysegments.KEY_OFFSET * tol.rotation_deg + 1e-9
    # outwards: farther from the bend's centre (the identity) than the dense rotations' 40°
    assert np.all(np.degrees(quat.angle(keys[inner])) > 40.0 + 0.1)
    monkeypatch.setattr(keysegments, "KEY_OFFSET", 0.0)
    on_path = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=tol)
    np.testing.assert_allclose(on_path.rotations[0], q[on_path.frames[0]], atol=1e-12)
    assert reduced.key_count < 0.9 * on_path.key_count
    # corners: straight turns about one axis, then another; the keys on the corners stay
    T = 61
    a = quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(np.minimum(np.arange(T), 30) * 2.0))
    b = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(np.maximum(np.arange(T) - 30, 0) * 2.0))
    corner = quat.multiply(b, a)
    moved = keysegments.offset_key_rotations(corner[None], np.radians(0.9))[0]
    assert _angles_deg(moved[30], corner[30]) < 1e-6


def test_every_frame_tracks_key_every_frame():
    pose = _awkward_pose()[:40]
    tracks = dance_keys.every_frame_bone_tracks(pose)
    assert [t.name for t in tracks] == list(POSE_BONES)
    assert all(len(t) == 40 for t in tracks)
    np.testing.assert_allclose(dance_keys.playback_pose(tracks, np.arange(40.0))[:, :3], pose[:, :3])


def test_looser_tolerances_give_fewer_keys():
    pose = _awkward_pose()
    tracks = dance_keys.pose_tracks(pose)
    counts = []
    for tol in (Tolerance(0.5, 0.01), Tolerance(), Tolerance(3.0, 0.1)):
        reduced = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=tol)
        _check_within(reduced, tracks, tol)
        counts.append(reduced.key_count)
    assert counts[0] > counts[1] > counts[2]


def test_blender_check_keeps_turns_blender_can_follow():
    from machinedancing.core.motion.keyfit import nlerp_y_controls

    pose = _awkward_pose()
    tracks = dance_keys.pose_tracks(pose)
    reduced = keyreduce.reduce_tracks(tracks, fps=30.0, tolerance=Tolerance(blender_deg=0.005))
    _check_within(reduced, tracks, Tolerance())
    for t, frames, cv in zip(tracks, reduced.frames, reduced.curves):
        if t.rotations is None or frames.shape[0] < 2:
            continue
        q = quat.make_continuous(quat.normalize(t.rotations), axis=0)[frames]
        theta = np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=-1)), 0.0, 1.0))
        _, worst = nlerp_y_controls(np.diff(frames), theta, cv[1:, 3] / 127.0)
        assert np.degrees(worst).max() <= 0.005 + 1e-9, t.name


@pytest.mark.parametrize("bad", [dict(rotation_deg=0.0), dict(position=-1.0), dict(rotation_deg=float("nan"))])
def test_bad_tolerances_are_refused(bad):
    with pytest.raises(ValueError, match="positive"):
        Tolerance(**bad)


def test_hand_made_dance_baked_and_reduced(shared_mmd):
    """A real dance baked at 30 fps and reduced: within tolerance, and about as many keys per bone
    as its author set (the file's upper body keys are exact; the legs come from IK)."""
    motion = vmd_file.read_vmd(shared_mmd / "galaxias_miku_v2.vmd")
    pose = np.asarray(bake.bake_motion(motion, frames=np.arange(0, 1200, dtype=float)).pose, dtype=float)
    tracks = dance_keys.pose_tracks(pose)
    reduced = keyreduce.reduce_tracks(tracks, fps=30.0)
    _check_within(reduced, tracks, Tolerance())
    per_bone = dict(zip(reduced.names, (f.shape[0] for f in reduced.frames)))
    authored = motion.bone_key_counts()
    for bone in ("頭", "左腕", "右ひじ"):
        in_range = np.sum((motion.bone_tracks()[bone].frames < 1200))
        assert per_bone[bone] <= 1.3 * in_range, (bone, per_bone[bone], in_range, authored[bone])
