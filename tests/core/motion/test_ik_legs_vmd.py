# SPDX-License-Identifier: GPL-3.0-or-later
"""IK-keyed legs in a VMD: held IK segments for standing feet, and the round trip through the
project's reader and bake back to the planted dance."""
from pathlib import Path

import numpy as np
import pytest

from machinedancing.core import pipeline
from machinedancing.core.model.generation import GeneratedDance
from machinedancing.core.motion import bake, dance_keys, foot_planting, vmd_file
from machinedancing.core.motion.curves import sample_track
from machinedancing.core.motion.keyreduce import Tolerance, TrackSamples
from machinedancing.core.motion.skeleton import STANDARD

from step_builders import step_sequence

ROOT = Path(__file__).resolve().parents[3]


def _dance(pose, fps=30.0) -> GeneratedDance:
    feet = foot_planting.plant_feet(pose, fps)
    T = pose.shape[0]
    return GeneratedDance(pose=feet.pose.astype(np.float32), times=np.arange(T) / fps, fps=fps, grid=None,
                          bars=np.zeros(0, dtype=np.int64), vocab=np.zeros(0, dtype=np.int64),
                          duration=(T - 1) / fps, feet=feet)


def _played(vmd_motion, T):
    motion = vmd_file.parse_vmd(vmd_file.serialize_vmd(vmd_motion))
    return motion, bake.bake_motion(motion, frames=np.arange(T, dtype=float))


def test_reduce_held_keys_a_held_run_once_at_each_end_and_nothing_inside():
    T = 120
    t = np.arange(T, dtype=float)
    loc = np.stack([np.sin(t / 9.0), 0.3 * np.cos(t / 5.0), t / 40.0], axis=1)
    held = np.zeros(T, dtype=bool)
    for a, b in ((20, 50), (70, 100)):
        loc[a:b + 1] = loc[a] + 1e-6 * np.sin(np.arange(b + 1 - a))[:, None]   # the solver's noise
        held[a:b + 1] = True
    reduced = dance_keys.reduce_held(TrackSamples("左足ＩＫ", locations=loc), held, fps=30.0,
                                     tolerance=Tolerance(position=0.05))
    frames = reduced.frames[0]
    for a, b in ((20, 50), (70, 100)):
        assert a in frames and b in frames and not np.any((frames > a) & (frames < b))
    from machinedancing.core.motion.vmd import BoneTrack

    track = BoneTrack.linear("左足ＩＫ", frames, locations=reduced.held_values[frames])
    track.interpolation = reduced.curves[0]
    played, _ = sample_track(track, t)
    assert np.abs(played - loc).max() <= 0.05 + 1e-9
    for a, b in ((20, 50), (70, 100)):
        assert np.ptp(played[a:b + 1], axis=0).max() == 0.0


def test_ik_legged_vmd_plays_back_the_planted_dance():
    dance = _dance(step_sequence()[0])
    T = dance.pose.shape[0]
    motion, baked = _played(pipeline.dance_to_vmd(dance, every_frame=True), T)
    assert all(motion.ik_enabled(c.ik_bone, np.arange(T)).all() for c in STANDARD.ik_chains)
    assert {"左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"} <= set(motion.bone_tracks())
    np.testing.assert_allclose(baked.pose, dance.pose, atol=1e-4)
    # reduced: the ankles within the IK bones' tolerance, a standing ankle still in MMD's playback
    motion, baked = _played(pipeline.dance_to_vmd(dance), T)
    want = STANDARD.joints_from_pose(dance.pose)
    for name in ("左足首", "右足首"):
        j = STANDARD.index(name)
        assert np.linalg.norm(baked.joints[:, j] - want[:, j], axis=-1).max() <= dance_keys.IK_POSITION_TOLERANCE + 1e-3
    on = dance.feet.contacts[:, 0]
    ankle = baked.joints[:, STANDARD.index("左足首")]
    steps = np.linalg.norm(np.diff(ankle, axis=0), axis=-1)[on[1:] & on[:-1]]
    assert steps.max() <= 1e-4
    assert len(motion.bone_tracks()["左足ＩＫ"]) <= 12           # two stances and a step, not 100 frames


def test_fk_legs_keep_todays_vmd():
    dance = _dance(step_sequence()[0])
    T = dance.pose.shape[0]
    motion, baked = _played(pipeline.dance_to_vmd(dance, ik_legs=False, every_frame=True), T)
    assert not any(motion.ik_enabled(c.ik_bone, np.arange(T)).any() for c in STANDARD.ik_chains)
    assert not any("ＩＫ" in name for name in motion.bone_tracks())
    np.testing.assert_allclose(baked.pose, dance.pose, atol=1e-5)


def test_generated_song_round_trips_as_an_ik_legged_vmd(shared_mmd, tmp_path):
    """WAVEFILE generated and written as `generate` writes it: read back and baked, the ankles are
    where the planted dance puts them (within the IK bones' tolerance) and the rest within the key
    reduction's; the IK bones keyed no more often than the hand-made dances key 足ＩＫ (3.1-8.0 a second)."""
    dance = pipeline.generate_dance(shared_mmd / "wavefile_short.mp3", beats=ROOT / "training" / "wavefile_short.beats.txt")
    out = tmp_path / "dance.vmd"
    pipeline.write_dance_vmd(dance, out)
    motion = vmd_file.read_vmd(out)
    T = dance.pose.shape[0]
    baked = bake.bake_motion(motion, frames=np.arange(T, dtype=float))
    want = STANDARD.joints_from_pose(dance.pose)
    ankles = [STANDARD.index(n) for n in ("左足首", "右足首")]
    d = np.linalg.norm(baked.joints[:, ankles] - want[:, ankles], axis=-1)
    assert d.max() <= dance_keys.IK_POSITION_TOLERANCE + 1e-3 and np.median(d) <= 0.01
    head = STANDARD.index("頭")
    assert np.linalg.norm(baked.joints[:, head] - want[:, head], axis=-1).max() <= 0.15
    tracks = motion.bone_tracks()
    for name in ("左足ＩＫ", "右足ＩＫ"):
        assert len(tracks[name]) / dance.duration <= 8.0


def test_ik_locations_and_goals_are_each_others_inverse_with_a_turned_leg_ik():
    """A turned 足ＩＫ swings its つま先ＩＫ about the ankle (MMD's rule for a child bone)."""
    from machinedancing.core.motion import quat

    rng = np.random.default_rng(4)
    locations = {name: rng.normal(size=(6, 3)) for name, _, _ in dance_keys.LEG_IK_BONES}
    rotations = {"左足ＩＫ": quat.normalize(rng.normal(size=(6, 4)))}
    goals = dance_keys.ik_goals_from_locations(locations, rotations)
    back = dance_keys.ik_locations_from_goals(goals, rotations)
    for name in locations:
        np.testing.assert_allclose(back[name], locations[name], atol=1e-12)
    toe, leg = (STANDARD.rest_heads[STANDARD.index(n)] for n in ("左つま先ＩＫ", "左足ＩＫ"))
    np.testing.assert_allclose(goals["左つま先ＩＫ"] - goals["左足ＩＫ"],
                               quat.rotate(rotations["左足ＩＫ"], toe - leg + locations["左つま先ＩＫ"]), atol=1e-12)
    unturned = dance_keys.ik_goals_from_locations(locations)
    np.testing.assert_allclose(unturned["右つま先ＩＫ"], goals["右つま先ＩＫ"], atol=1e-12)
