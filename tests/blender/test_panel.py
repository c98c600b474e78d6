# SPDX-License-Identifier: GPL-3.0-or-later
"""The sidebar: registered in the 3D View's N panel, polls, and draws in every state.

Background Blender draws no regions, so each panel's draw() runs on a layout that
checks every call against Blender's own UILayout RNA (functions, keyword
arguments, icons), every property against its owner's RNA and every operator
against the registered ones (see layout_recorder.py).
"""
from types import SimpleNamespace

import pytest

import bpy

from layout_recorder import RecordingLayout
from machinedancing.blender.armature import create_standard_armature
from rigs import mixamo_tpose
from songs import add_sound_strip, write_song

PANELS = ("VIEW3D_PT_machinedancing", "VIEW3D_PT_machinedancing_bones", "VIEW3D_PT_machinedancing_files")


def _draw(name: str) -> RecordingLayout:
    cls = getattr(bpy.types, name)
    assert cls.poll(bpy.context) if hasattr(cls, "poll") else True
    layout = RecordingLayout()
    cls.draw(SimpleNamespace(layout=layout), bpy.context)
    return layout


def test_panels_live_in_the_sidebar_tab(scene):
    for name in PANELS:
        cls = getattr(bpy.types, name)
        assert cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI"
        assert cls.bl_category == "MachineDancing"
    assert bpy.types.VIEW3D_PT_machinedancing_bones.bl_parent_id == "VIEW3D_PT_machinedancing"


def test_draw_on_an_empty_scene(scene):
    main = _draw("VIEW3D_PT_machinedancing")
    ops = [c["idname"] for c in main.calls("operator")]
    assert ops[0] == "machinedancing.generate_dance"           # the big button comes first
    assert main.calls("operator")[0]["text"] == "Generate dance"
    assert {"machinedancing.create_armature", "machinedancing.detect_beats"} <= set(ops)
    props = {c["property"] for c in main.calls("prop")}
    assert {"target", "music_source", "model_source", "seed", "variation", "beat_accent", "use_marker_range", "key_density",
            "key_rotation_tolerance", "key_position_tolerance"} <= props
    assert any("No sound strip" in t for t in main.texts())
    bones = _draw("VIEW3D_PT_machinedancing_bones")
    assert "No armature" in bones.texts()
    files = _draw("VIEW3D_PT_machinedancing_files")
    assert [c["idname"] for c in files.calls("operator")] == [
        "machinedancing.import_vmd", "machinedancing.export_vmd", "machinedancing.train_model"]


def test_draw_with_armature_strip_markers_and_files(scene, tmp_path):
    write_song(tmp_path / "song.wav", bars=2)
    add_sound_strip(scene, tmp_path / "song.wav", frame_start=5)
    for i in range(9):
        scene.timeline_markers.new("Bar" if i % 4 == 0 else "b", frame=10 + 15 * i)
    create_standard_armature()
    main = _draw("VIEW3D_PT_machinedancing")
    assert [c["search"] for c in main.calls("prop_search")] in (["strips_all"], ["sequences_all"])
    assert any("9 markers, 3 bar starts, frames 10-130" in t for t in main.texts())
    corrections = [c for c in main.calls("operator") if c["idname"] in (
        "machinedancing.halve_tempo", "machinedancing.double_tempo", "machinedancing.shift_bars")]
    assert [c["text"] for c in corrections] == ["½ tempo", "2× tempo", "Bar earlier", "Bar later"]
    assert any("Using active: MMD Standard" in t for t in main.texts())


def test_draw_with_file_sources_and_own_range(scene):
    create_standard_armature()
    st = scene.machinedancing
    st.music_source, st.model_source, st.use_marker_range = "FILE", "FILE", False
    main = _draw("VIEW3D_PT_machinedancing")
    props = {c["property"] for c in main.calls("prop")}
    assert {"audio_file", "audio_start_frame", "model_file", "frame_start", "frame_end"} <= props
    assert not main.calls("prop_search")


def test_bone_mapping_is_shown_and_editable(scene):
    rig = mixamo_tpose()
    bpy.context.view_layer.objects.active = rig
    shown = _draw("VIEW3D_PT_machinedancing_bones")
    assert any("Mixamo" in t for t in shown.texts())
    assert "mixamorig:LeftForeArm" in shown.texts()          # found by name, shown read-only
    assert [c["idname"] for c in shown.calls("operator")] == ["machinedancing.auto_map_bones"]
    assert bpy.ops.machinedancing.auto_map_bones() == {"FINISHED"}
    edit = _draw("VIEW3D_PT_machinedancing_bones")
    searches = edit.calls("prop_search")
    assert len(searches) == 20 and all(c["search"] == "bones" for c in searches)
    # an edit in the mapping is what generation uses
    item = next(i for i in rig.machinedancing.bone_map if i.role == "左ひじ")
    item.bone = ""
    edit = _draw("VIEW3D_PT_machinedancing_bones")
    assert any("Required: 左ひじ" in t for t in edit.texts())
    from machinedancing.blender.properties import bone_map_for
    assert "左ひじ" not in bone_map_for(rig).bones


def test_recorder_rejects_what_blender_would_reject(scene):
    layout = RecordingLayout()
    with pytest.raises(TypeError):
        layout.prop(scene.machinedancing, "no_such_property")
    with pytest.raises(TypeError):
        layout.label(text="x", icon="NO_SUCH_ICON")
    with pytest.raises(TypeError):
        layout.operator("machinedancing.generate_dance", txt="typo")
    with pytest.raises((KeyError, AttributeError, RuntimeError)):
        layout.operator("machinedancing.no_such_operator")
