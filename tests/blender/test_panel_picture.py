# SPDX-License-Identifier: GPL-3.0-or-later
"""The README's picture of the sidebar: every MachineDancing panel's draw() recorded on a
realistic scene (standard armature, a song as a sound strip, beat markers) and drawn by
panel_picture.py.  Set MACHINEDANCING_UPDATE_DOCS=1 to also write docs/images/panel.png
(only from a bpy that can make sound strips, so the picture shows the usual music source).
"""
from __future__ import annotations

import os
import shutil
import unicodedata
from pathlib import Path

import numpy as np
import pytest

import bpy

import panel_picture
from machinedancing.blender import markers, panel
from songs import add_sound_strip, write_song

ROOT = Path(__file__).resolve().parents[2]
WIDGETS = ("operator", "prop", "prop_search")
HORIZONTAL = ("row", "split")
CONTAINERS = ("row", "column", "box", "split", "column_flow", "grid_flow")


def widget_lines(log: list) -> int:
    """How many lines of widgets a draw() log asks for.

    A widget in a row (or split) shares the line of the outermost row holding it; any
    other widget is a line of its own.  (panel.py nests no columns inside rows.)
    """
    lines = set()
    ancestors: list[tuple[str, int]] = []          # (kind, log index) of the open containers by depth
    for i, (depth, kind, _kw) in enumerate(log):
        if kind == "set":
            continue
        del ancestors[depth:]
        if kind in WIDGETS:
            rows = [index for k, index in ancestors if k in HORIZONTAL]
            lines.add(rows[0] if rows else i)
        elif kind in CONTAINERS:
            ancestors.append((kind, i))
    return len(lines)


@pytest.fixture
def dance_scene(scene, tmp_path):
    """The standard armature, a 4-bar song playing from frame 1 and its beats as markers (three unsure)."""
    settings = scene.machinedancing
    song = tmp_path / "song.wav"
    grid = write_song(song, bpm=120.0, bars=4)
    try:
        add_sound_strip(scene, song, frame_start=1, name="song.wav")
        settings.sound_strip = "song.wav"
        strip = True
    except pytest.skip.Exception:          # bpy 4.2 from PyPI has no audio: the file source instead
        settings.music_source = "FILE"
        settings.audio_file = str(song)
        settings.audio_start_frame = 1
        strip = False
    unsure = np.zeros(len(grid.times), bool)
    unsure[9:12] = True                                  # three beats the tracker was unsure of: 'Bar 3?', ...
    assert markers.grid_to_markers(scene, grid, time_zero_frame=1, unsure=unsure) == len(grid.times)
    assert bpy.ops.machinedancing.create_armature() == {"FINISHED"}
    settings.variation = 0.3
    # the sections Generate Dance leaves in the panel (those of WAVEFILE's song: a longer song than this one)
    settings.sections = "A 1–12 · B 13–16 · B′ 17–20 · C 21–27 · D 28–31 · A 32–46 · E 47–52"
    return scene, strip


def test_the_sidebar_picture_shows_every_panel_as_drawn(dance_scene, tmp_path):
    scene, strip = dance_scene
    settings = scene.machinedancing
    tab = {name for name in dir(bpy.types)
           if getattr(getattr(bpy.types, name), "bl_category", None) == "MachineDancing"
           and issubclass(getattr(bpy.types, name), bpy.types.Panel)}
    assert {cls.bl_idname for cls in panel.classes} == tab               # no panel left out
    records = panel_picture.record_panels(bpy.context, panel.classes)
    assert [r.idname for r in records] == [cls.bl_idname for cls in panel.classes]
    assert records[0].parent is None and all(r.parent == records[0].idname for r in records[1:])

    main = records[0].log
    operators = [kw for _, kind, kw in main if kind == "operator"]
    assert operators[0]["idname"] == "machinedancing.generate_dance" and operators[0]["text"] == "Generate dance"
    assert ("set", {"attribute": "scale_y", "value": 2.0}) in [(k, kw) for _, k, kw in main]

    picture = panel_picture.render_panels(records, tmp_path / "panel.png")
    from PIL import Image

    with Image.open(picture.path) as image:
        assert image.size == picture.size
        pixels = np.asarray(image.convert("RGB"))
    scale = 2
    assert pixels.shape[1] == (panel_picture.REGION_W + panel_picture.TAB_W) * scale
    assert pixels.shape[0] > pixels.shape[1]
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 100         # text, icons, widgets: not blank
    assert [label for label, _ in picture.panels] == [r.label for r in records]

    # every widget is painted where the picture says, and they fill the lines draw() asked for
    assert all(w.alpha == 1.0 for w in picture.widgets)                 # nothing disabled here
    for w in picture.widgets:
        x0, y0, x1, y1 = w.box
        assert tuple(pixels[(y0 + y1) // 2, x0 + scale + 1]) == w.edge_color, (w.kind, w.text)
    centres = {(w.box[1] + w.box[3]) // 2 for w in picture.widgets}
    assert len(centres) == sum(widget_lines(r.log) for r in records)

    # the big button: first, full width, twice the height of an ordinary button, button grey
    generate = picture.widgets[0]
    assert generate.source["idname"] == "machinedancing.generate_dance" and generate.text == "Generate dance"
    create = next(w for w in picture.widgets if w.source.get("idname") == "machinedancing.create_armature")
    gx0, gy0, gx1, gy1 = generate.box
    assert gy1 - gy0 == 2 * (create.box[3] - create.box[1])
    assert gx1 - gx0 >= 0.8 * panel_picture.REGION_W * scale
    inside = pixels[gy0 + 4:gy1 - 4, gx0 + 4:gx1 - 4].reshape(-1, 3)
    assert (inside == panel_picture.TOOL).all(axis=1).mean() > 0.8

    # values come from the real properties
    pointer = next(w for w in picture.widgets if w.kind == "pointer")
    assert pointer.text == settings.target.name
    chosen = [w.text for w in picture.widgets if w.kind == "enum" and w.edge_color == panel_picture.SELECTED]
    music = settings.bl_rna.properties["music_source"].enum_items[settings.music_source].name
    model = settings.bl_rna.properties["model_source"].enum_items[settings.model_source].name
    repeats = settings.bl_rna.properties["repeat_mode"].enum_items[settings.repeat_mode].name
    assert chosen == [music, model, repeats]
    for name in ("follow_repeats", "follow_energy", "use_marker_range"):
        box = next(w for w in picture.widgets if w.kind == "checkbox" and w.source.get("property") == name)
        assert (box.edge_color == panel_picture.SELECTED) == getattr(settings, name)
    # the caption owns up when Japanese names had to be shown in English
    texts = [kw.get("text", "") for r in records for _, k, kw in r.log if k == "label"]
    assert any("A 1–12" in t and "C 21–27" in t for t in texts)          # the sections, a few to a line
    japanese = any(unicodedata.east_asian_width(c) in "WF" for t in texts for c in t)
    assert picture.replaced_text == japanese
    assert ("English aliases" in " ".join(picture.caption)) == japanese

    if os.environ.get("MACHINEDANCING_UPDATE_DOCS") and strip:
        docs = ROOT / "docs" / "images"
        docs.mkdir(parents=True, exist_ok=True)
        shutil.copy(picture.path, docs / "panel.png")


def test_recorded_flags_reach_the_picture(scene, tmp_path):
    """enabled / alert set on a layout change how its later widgets are painted."""
    layout = panel_picture.PictureLayout()
    settings = scene.machinedancing
    layout.operator("machinedancing.detect_beats")
    row = layout.row()
    row.alert = True
    row.operator("machinedancing.detect_beats")
    col = layout.column()
    col.enabled = False
    col.prop(settings, "seed")
    with pytest.raises(AttributeError):
        col.no_such_flag = True
    record = panel_picture.PanelRecord("TEST_PT_flags", "Flags", layout.log)
    picture = panel_picture.render_panels([record], tmp_path / "flags.png")
    plain, alert, disabled = picture.widgets
    assert plain.edge_color == panel_picture.TOOL and alert.edge_color == panel_picture.ALERT
    assert plain.alpha == alert.alpha == 1.0 and disabled.alpha < 1.0
    from PIL import Image

    with Image.open(picture.path) as image:
        pixels = np.asarray(image.convert("RGB")).astype(int)
    x0, y0, x1, y1 = disabled.box
    edge = pixels[(y0 + y1) // 2, x0 + 3]
    # half-transparent over the panel: between the field colour and the panel's
    assert not np.array_equal(edge, panel_picture.FIELD)
    assert (np.minimum(panel_picture.FIELD, panel_picture.PANEL_BODY) <= edge).all()
    assert (edge <= np.maximum(panel_picture.FIELD, panel_picture.PANEL_BODY)).all()
