# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad input: each operator reports what to do (no traceback) and leaves the scene unchanged."""
import re

import numpy as np
import pytest

import bpy

from machinedancing.blender import markers
from machinedancing.blender.armature import create_standard_armature
from rigs import build_armature
from songs import write_song
from vmds import write_test_vmd


def _fails(op, match, snapshot, **kwargs):
    before = snapshot()
    with pytest.raises(RuntimeError) as info:
        op(**kwargs)
    message = str(info.value)
    assert "Traceback" not in message and "bug" not in message
    assert re.search(match, message), message
    assert snapshot() == before
    return message


@pytest.fixture
def ready(scene, tmp_path, tiny_model):
    """A scene where generation works: the standard armature, a song file, markers, a model."""
    grid = write_song(tmp_path / "song.wav", bpm=120.0, bars=6)
    st = scene.machinedancing
    st.music_source, st.audio_file = "FILE", str(tmp_path / "song.wav")
    st.model_source, st.model_file = "FILE", str(tiny_model[0])
    markers.grid_to_markers(scene, grid, time_zero_frame=1)
    obj = create_standard_armature()
    return scene, obj, tmp_path


def test_the_ready_scene_generates(ready):
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}


def test_no_armature_selected(ready, snapshot):
    scene, obj, _ = ready
    bpy.context.view_layer.objects.active = None
    _fails(bpy.ops.machinedancing.generate_dance, "no armature selected.*Create standard armature", snapshot)
    _fails(bpy.ops.machinedancing.export_vmd, "no armature selected", snapshot, filepath="/tmp/x.vmd")


def test_fewer_than_two_bars_of_markers(ready, snapshot):
    scene, *_ = ready
    for m in list(scene.timeline_markers)[6:]:
        scene.timeline_markers.remove(m)
    _fails(bpy.ops.machinedancing.generate_dance, "two bars.*Detect beats", snapshot)
    scene.timeline_markers.clear()
    _fails(bpy.ops.machinedancing.generate_dance, "(marker|two bars).*Detect beats", snapshot)


def test_no_audio(ready, snapshot):
    scene, *_ = ready
    st = scene.machinedancing
    st.music_source = "STRIP"
    _fails(bpy.ops.machinedancing.generate_dance, "no audio.*sound strip", snapshot)
    _fails(bpy.ops.machinedancing.detect_beats, "no audio.*sound strip", snapshot)
    st.music_source, st.audio_file = "FILE", ""
    _fails(bpy.ops.machinedancing.generate_dance, "no audio file chosen", snapshot)
    st.audio_file = "/nonexistent/song.wav"
    _fails(bpy.ops.machinedancing.detect_beats, "no such audio file", snapshot)


def test_unreadable_files(ready, snapshot):
    scene, obj, tmp = ready
    (tmp / "junk.wav").write_bytes(b"RIFF\x00\x00not really a wave file" * 10)
    (tmp / "junk.vmd").write_bytes(b"Vocaloid Motion Data 0002\x00\x00\x00\x00\x00" + b"\x01" * 7)
    (tmp / "junk.npz").write_bytes(b"PK\x03\x04 not a model")
    st = scene.machinedancing
    good_audio = st.audio_file
    st.audio_file = str(tmp / "junk.wav")
    _fails(bpy.ops.machinedancing.generate_dance, "junk.wav", snapshot)
    _fails(bpy.ops.machinedancing.detect_beats, "junk.wav", snapshot)
    st.audio_file = good_audio
    st.model_file = str(tmp / "junk.npz")
    _fails(bpy.ops.machinedancing.generate_dance, "junk.npz", snapshot)
    # a broken VMD: onto the active armature, and with none active (no new armature is left behind)
    _fails(bpy.ops.machinedancing.import_vmd, "junk.vmd", snapshot, filepath=str(tmp / "junk.vmd"))
    bpy.context.view_layer.objects.active = None
    _fails(bpy.ops.machinedancing.import_vmd, "junk.vmd", snapshot, filepath=str(tmp / "junk.vmd"))
    _fails(bpy.ops.machinedancing.train_model, "no such folder", snapshot, directory=str(tmp / "nope") + "/")
    _fails(bpy.ops.machinedancing.train_model, "nope.toml: no such training manifest", snapshot,
           manifest=str(tmp / "nope.toml"))
    _fails(bpy.ops.machinedancing.train_model, "no folder or manifest chosen", snapshot)


def test_model_of_another_version(ready, snapshot, tiny_model):
    scene, obj, tmp = ready
    with np.load(tiny_model[0]) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["format_version"] = np.array(int(arrays["format_version"]) + 1, dtype=np.int64)
    np.savez(tmp / "future.npz", **arrays)
    scene.machinedancing.model_file = str(tmp / "future.npz")
    _fails(bpy.ops.machinedancing.generate_dance, "format version.*retrain", snapshot)


def test_armature_where_no_bone_maps(ready, snapshot):
    scene, obj, tmp = ready
    rig = build_armature("Robot", [("Bone", None, (0, 0, 0), (0, 0, 1), 0.0),
                                   ("Bone.001", "Bone", (0, 0, 1), (0, 0, 2), 0.0)])
    bpy.context.view_layer.objects.active = rig
    _fails(bpy.ops.machinedancing.generate_dance, "Robot: no bone matches.*panel", snapshot)
    write_test_vmd(tmp / "dance.vmd")
    _fails(bpy.ops.machinedancing.import_vmd, "Robot: no bone matches", snapshot, filepath=str(tmp / "dance.vmd"))
    _fails(bpy.ops.machinedancing.export_vmd, "Robot: no bone matches", snapshot, filepath=str(tmp / "o.vmd"))


def test_missing_required_bone_is_named(ready, snapshot):
    scene, obj, tmp = ready
    bones = [("hips", None, (0, 0, 1), (0, 0, 1.1), 0.0), ("spine", "hips", (0, 0, 1.1), (0, 0, 1.3), 0.0),
             ("head", "spine", (0, 0, 1.5), (0, 0, 1.7), 0.0)]
    for s, x in (("L", 0.2), ("R", -0.2)):
        bones += [(f"upper_arm.{s}", "spine", (x, 0, 1.4), (2 * x, 0, 1.2), 0.0),
                  (f"forearm.{s}", f"upper_arm.{s}", (2 * x, 0, 1.2), (3 * x, 0, 1.0), 0.0),
                  (f"thigh.{s}", "hips", (x / 2, 0, 0.9), (x / 2, 0, 0.5), 0.0)]
    rig = build_armature("NoKnees", bones)
    bpy.context.view_layer.objects.active = rig
    _fails(bpy.ops.machinedancing.generate_dance, "NoKnees: required bone.*左ひざ \\(knee.L\\)", snapshot)


def test_export_without_an_action(ready, snapshot):
    _fails(bpy.ops.machinedancing.export_vmd, "no action to export.*generate or import", snapshot,
           filepath="/tmp/none.vmd")


def test_markers_outside_the_song(ready, snapshot):
    scene, *_ = ready
    for m in scene.timeline_markers:
        m.frame += 100000
    _fails(bpy.ops.machinedancing.generate_dance, "outside the song", snapshot)


def test_a_vmd_too_long_to_import_is_refused_before_baking(ready, snapshot):
    """A tiny file whose last key sits 18 hours in would ask for millions of baked frames (up to 2³² - 1)."""
    from machinedancing.core.motion import quat
    from machinedancing.core.motion.vmd import BoneTrack, VmdMotion
    from machinedancing.core.motion.vmd_file import write_vmd

    scene, obj, tmp = ready
    head = BoneTrack.linear("頭", np.array([0, 2_000_000]), None,
                            quat.from_axis_angle(np.array([[0.0, 1.0, 0.0]] * 2), np.array([0.0, 0.3])))
    write_vmd(VmdMotion.from_bone_tracks([head]), tmp / "endless.vmd")
    bpy.context.view_layer.objects.active = obj
    _fails(bpy.ops.machinedancing.import_vmd, "endless.vmd.*frame 2000000.*cut the motion", snapshot,
           filepath=str(tmp / "endless.vmd"))
    bpy.context.view_layer.objects.active = None
    _fails(bpy.ops.machinedancing.import_vmd, "endless.vmd.*cut the motion", snapshot,
           filepath=str(tmp / "endless.vmd"))


def test_export_to_a_folder_or_below_a_file_says_so(ready, snapshot):
    scene, obj, tmp = ready
    write_test_vmd(tmp / "dance.vmd")
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.machinedancing.import_vmd(filepath=str(tmp / "dance.vmd")) == {"FINISHED"}
    (tmp / "a file").write_text("not a folder")
    before = sorted(p.name for p in tmp.iterdir())
    _fails(bpy.ops.machinedancing.export_vmd, "is a folder.*file name", snapshot, filepath=str(tmp))
    _fails(bpy.ops.machinedancing.export_vmd, "a file.*choose another file", snapshot,
           filepath=str(tmp / "a file" / "out.vmd"))
    _fails(bpy.ops.machinedancing.export_vmd, "no file name", snapshot, filepath="")
    assert sorted(p.name for p in tmp.iterdir()) == before          # nothing half-written
