# SPDX-License-Identifier: GPL-3.0-or-later
"""Legs keyed through MMD's leg IK in Blender: Generate Dance on the standard armature keys the IK
target bones (a standing foot one held key) with the IK constraints on; a rig without leg IK gets FK."""
from pathlib import Path

import numpy as np

import bpy

from machinedancing.blender import keyframes, markers
from machinedancing.blender.armature import create_standard_armature
from machinedancing.core import pipeline
from machinedancing.core.motion.skeleton import STANDARD
from rigs import world_heads
from test_generate import _setup

ROOT = Path(__file__).resolve().parents[2]


def _curves(obj):
    return {(fc.data_path, fc.array_index): fc for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}


def _key_frames(fc) -> np.ndarray:
    return np.array([kp.co[0] for kp in fc.keyframe_points])


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def test_generate_keys_the_legs_through_ik_on_the_standard_armature(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0], start=1, bars=12)
    obj = create_standard_armature(with_mannequin=False)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    curves = _curves(obj)
    first, last = markers.marker_frame_range(scene)
    # the four leg IK constraints on, the target bones keyed (sparse), the legs' FK keys sparse too
    for side in "左右":
        for bone, target in (("ひざ", "足ＩＫ"), ("足首", "つま先ＩＫ")):
            fc = curves[(f'pose.bones["{side}{bone}"].constraints["IK"].influence', 0)]
            assert [tuple(kp.co) for kp in fc.keyframe_points] == [(first, 1.0)]
            for i in range(3):
                assert len(curves[(keyframes.location_path(side + target), i)].keyframe_points) < 0.5 * (last - first)
        assert len(curves[(keyframes.rotation_path(side + "ひざ"), 0)].keyframe_points) < 0.5 * (last - first)
    # the dance the operator made: the core's, planted
    dance = pipeline.generate_dance(tmp_path / "my song.wav", beats=markers.markers_to_grid(scene, 1.0, 30.0),
                                    model=tiny_model[0])
    joints = STANDARD.joints_from_pose(np.asarray(dance.pose, dtype=float))
    ankles = [STANDARD.index(n) for n in ("左足首", "右足首")]
    frames = np.arange(first, last + 1)
    got = []
    for f in frames:
        scene.frame_set(int(f))
        got.append(world_heads(obj, ["左足首", "右足首"]))
    got = np.array(got)[..., [0, 2, 1]] / 0.08                        # MMD units and axes
    want = joints[frames - 1][:, ankles]
    d = np.linalg.norm(got - want, axis=-1)
    # Blender's IK puts the ankles where the targets are: the planted ankles, within the targets'
    # key tolerance (0.1 u) in the air
    assert d.max() <= 0.11 and np.median(d) <= 0.02, (d.max(), np.median(d))
    # a standing ankle is one held key of its target, and does not move
    a, b = _longest_run(dance.feet.contacts[frames - 1, 0])
    assert b - a >= 3, "the dance has no standing left ankle to test"
    for i in range(3):
        kf = _key_frames(curves[(keyframes.location_path("左足ＩＫ"), i)])
        assert not np.any((kf > frames[a]) & (kf < frames[b - 1])), (kf, frames[a], frames[b - 1])
    assert np.linalg.norm(got[a:b, 0] - got[a, 0], axis=-1).max() <= 0.01
    # moving the target moves the foot (the user edits a step)
    scene.frame_set(int(frames[a]))
    before = world_heads(obj, ["左足首"])[0]
    obj.pose.bones["左足ＩＫ"].location[2] += 0.04                   # a bone pointing ahead: local z is up
    bpy.context.view_layer.update()
    assert np.linalg.norm(world_heads(obj, ["左足首"])[0] - before - [0, 0, 0.04]) < 1e-3


def test_generate_onto_an_armature_whose_ik_is_muted_keys_fk_legs(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0], start=1)
    obj = create_standard_armature(with_mannequin=False)
    obj.pose.bones["右ひざ"].constraints["IK"].mute = True            # not MMD's leg IK any more
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    curves = _curves(obj)
    assert not any("ＩＫ" in path for path, _ in curves)
    assert all([kp.co[1] for kp in fc.keyframe_points] == [0.0]
               for (path, _), fc in curves.items() if path.endswith(".influence"))


def _exported(obj, path):
    from machinedancing.blender import vmd_export
    from machinedancing.core.motion import vmd_file

    info = vmd_export.export_vmd(obj, path)
    return info, vmd_file.read_vmd(path)


def _check_played_ankles(motion, dance, frames) -> None:
    """MMD's playback of ``motion`` (the project's bake) at scene ``frames`` puts the ankles where the
    generated ``dance`` does: within the IK targets' 0.1 u key tolerance in the air, 0.02 u at the median."""
    from machinedancing.core.motion import bake

    baked = bake.bake_motion(motion, frames=frames - 1.0)
    ankles = [STANDARD.index(n) for n in ("左足首", "右足首")]
    want = STANDARD.joints_from_pose(np.asarray(dance.pose, dtype=float))[frames - 1][:, ankles]
    d = np.linalg.norm(baked.joints[:, ankles] - want, axis=-1)
    assert d.max() <= 0.11 and np.median(d) <= 0.02, (d.max(), np.median(d))


def test_export_keeps_ik_keyed_legs_as_they_are(scene, tmp_path, tiny_model):
    """Generate Dance's IK-keyed legs export as 足ＩＫ / つま先ＩＫ keys with IK on, a standing foot one held
    segment; MMD's playback of the file (the project's bake) puts the ankles where the dance does."""
    _setup(scene, tmp_path, tiny_model[0], start=1, bars=12)
    obj = create_standard_armature(with_mannequin=False)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    first, last = markers.marker_frame_range(scene)
    info, motion = _exported(obj, tmp_path / "out.vmd")
    assert not info["reduced"]                                       # the action's own keys
    frames = np.arange(first, last + 1)
    for name in ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"):
        assert motion.ik_enabled(name, frames - 1.0).all()
    tracks = motion.bone_tracks()
    ik_keys = _key_frames(_curves(obj)[(keyframes.location_path("左足ＩＫ"), 0)]) - 1
    assert len(tracks["左足ＩＫ"]) <= len(ik_keys) + 2 and len(tracks["左足ＩＫ"]) < 0.5 * len(frames)
    dance = pipeline.generate_dance(tmp_path / "my song.wav", beats=markers.markers_to_grid(scene, 1.0, 30.0),
                                    model=tiny_model[0])
    a, b = _longest_run(dance.feet.contacts[frames - 1, 0])
    kf = np.asarray(tracks["左足ＩＫ"].frames)
    assert not np.any((kf > frames[a] - 1) & (kf < frames[b - 1] - 1))
    _check_played_ankles(motion, dance, frames)


def test_export_of_an_fk_action_keeps_fk_legs_with_ik_off(scene, tmp_path):
    from dances import synthetic_pose
    from machinedancing.blender import pose_keyframes

    obj = create_standard_armature(with_mannequin=False)
    pose_keyframes.write_pose_keyframes(obj, synthetic_pose(40, seed=2), frame_start=1)      # FK, IK keyed off
    _, motion = _exported(obj, tmp_path / "fk.vmd")
    assert not any("ＩＫ" in name for name in motion.bone_tracks())
    assert not any(motion.ik_enabled(name, np.arange(40.0)).any() for name in ("左足ＩＫ", "右つま先ＩＫ"))


def test_export_follows_the_ik_being_switched_off_and_on(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0], start=1)
    obj = create_standard_armature(with_mannequin=False)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    for fc in keyframes.action_fcurves(obj.animation_data.action, obj):
        if fc.data_path == 'pose.bones["左ひざ"].constraints["IK"].influence':
            fc.keyframe_points.insert(100, 0.0).interpolation = "CONSTANT"
            fc.keyframe_points.insert(150, 1.0).interpolation = "CONSTANT"
    _, motion = _exported(obj, tmp_path / "switch.vmd")
    on = motion.ik_enabled("左足ＩＫ", np.array([98.0, 99.0, 148.0, 149.0]))
    assert on.tolist() == [True, False, False, True]
    assert motion.ik_enabled("右足ＩＫ", np.arange(200.0)).all()


def test_generated_ik_legs_round_trip_through_blender(scene, shared_mmd, tmp_path):
    """A real song: generate in Blender (the bundled model), export, read and bake: the ankles where the
    generated dance puts them (within the IK targets' 0.1 u key tolerance), the IK bones keyed about as
    often as the hand-made dances key their 足ＩＫ (3.1-8.0 a second)."""
    song = shared_mmd / "wavefile_short.mp3"
    grid = pipeline.generate_dance(song, beats=ROOT / "training" / "wavefile_short.beats.txt", plant=False).grid
    settings = scene.machinedancing
    settings.music_source, settings.audio_file, settings.audio_start_frame = "FILE", str(song), 1
    markers.grid_to_markers(scene, grid, time_zero_frame=1)
    obj = create_standard_armature(with_mannequin=False)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    _, motion = _exported(obj, tmp_path / "wavefile.vmd")
    first, last = markers.marker_frame_range(scene)
    frames = np.arange(first, last + 1)
    tracks = motion.bone_tracks()
    for name in ("左足ＩＫ", "右足ＩＫ"):
        assert 3.0 <= len(tracks[name]) / (len(frames) / 30.0) <= 8.0
    dance = pipeline.generate_dance(song, beats=markers.markers_to_grid(scene, 1.0, 30.0))
    _check_played_ankles(motion, dance, frames)


def test_import_of_a_hand_made_dance_keeps_its_ik_keys_and_export_writes_them_back(scene, shared_mmd, tmp_path):
    """WAVEFILE (legs keyed through 足ＩＫ / つま先ＩＫ, as hand-made dances are) onto the standard
    armature: its IK bones' own keys on the target bones, the IK on; exported, the same keys again."""
    from machinedancing.blender import vmd_import
    from machinedancing.core.motion import vmd_file

    path = shared_mmd / "wavefile_v2.vmd"
    source = vmd_file.read_vmd(path).bone_tracks()
    result = vmd_import.import_vmd(path)
    obj = result.armature
    curves = _curves(obj)
    for name in ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"):
        for i in range(3):
            np.testing.assert_array_equal(_key_frames(curves[(keyframes.location_path(name), i)]),
                                          np.asarray(source[name].frames) + 1)
    assert curves[('pose.bones["左ひざ"].constraints["IK"].influence', 0)].keyframe_points[0].co[1] == 1.0
    # the foot follows its target
    bpy.context.scene.frame_set(500)
    before = world_heads(obj, ["右足首"])[0]
    obj.pose.bones["右足ＩＫ"].location[0] += 0.03
    bpy.context.view_layer.update()
    assert np.linalg.norm(world_heads(obj, ["右足首"])[0] - before - [-0.03, 0, 0]) < 3e-3
    bpy.context.scene.frame_set(501)
    _, motion = _exported(obj, tmp_path / "again.vmd")
    back = motion.bone_tracks()
    for name in ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"):
        np.testing.assert_array_equal(back[name].frames, source[name].frames)
        np.testing.assert_allclose(back[name].locations, source[name].locations, atol=1e-3)
    assert motion.ik_enabled("左足ＩＫ", np.arange(2810.0)).all()


def test_import_of_an_fk_vmd_keys_the_ik_off(scene, tmp_path):
    """A VMD whose leg IK is off (``generate --fk-legs``, ``convert``) imports as FK: no target keys,
    the IK constraints keyed off."""
    from machinedancing.blender import vmd_import
    from machinedancing.core.motion import vmd, vmd_file
    from vmds import write_test_vmd

    write_test_vmd(tmp_path / "ik.vmd")
    tracks = vmd_file.read_vmd(tmp_path / "ik.vmd").bone_tracks()
    fk = vmd.VmdMotion.from_bone_tracks([t for n, t in tracks.items() if "ＩＫ" not in n],
                                        ik_enabled={n: False for n in ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")})
    vmd_file.write_vmd(fk, tmp_path / "fk.vmd")
    obj = vmd_import.import_vmd(tmp_path / "fk.vmd").armature
    curves = _curves(obj)
    assert not any("ＩＫ" in path for path, _ in curves)
    influence = [fc for (path, _), fc in curves.items() if path.endswith(".influence")]
    assert len(influence) == 4 and all(fc.keyframe_points[0].co[1] == 0.0 for fc in influence)
