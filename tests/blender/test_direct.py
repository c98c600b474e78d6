# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's Direct operators (issue 22) on a generated action: the plan kept with the action and
read back, each operation's F-curve keys outside its region untouched (a hand edit included), inside
changed, locks kept, undo restoring the action exactly; on the standard armature (MMD leg IK as
mmd_tools sets it up) and a Mixamo-named FK rig."""
import json

import numpy as np
import pytest

import bpy

from machinedancing.blender import directing, keyframes, markers
from machinedancing.blender.armature import create_standard_armature
from rigs import mixamo_tpose
from songs import write_song

BARS = 16


def _setup(scene, tmp_path, model_path):
    grid = write_song(tmp_path / "song.wav", bpm=120.0, bars=BARS, seed=4)
    st = scene.machinedancing
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(tmp_path / "song.wav"), 1
    st.model_source, st.model_file = "FILE", str(model_path)
    markers.grid_to_markers(scene, grid, time_zero_frame=1)
    return grid


def _points(obj) -> dict:
    """{(data path, index): [(frame, value, left handle, right handle, interpolation)]} of the action."""
    out = {}
    for fc in keyframes.action_fcurves(obj.animation_data.action, obj):
        out[(fc.data_path, fc.array_index)] = [(tuple(kp.co), tuple(kp.handle_left), tuple(kp.handle_right),
                                                kp.interpolation) for kp in fc.keyframe_points]
    return out


def _outside(points: dict, lo: float, hi: float) -> dict:
    return {k: [p for p in v if not lo <= p[0][0] <= hi] for k, v in points.items()}


def _inside(points: dict, lo: float, hi: float) -> dict:
    return {k: [p for p in v if lo <= p[0][0] <= hi] for k, v in points.items()}


def _bar_frame(plan, number: int) -> float:
    """The scene frame (time 0 at frame 1) where bar ``number`` starts."""
    grid = plan.grid()
    return 1.0 + float(grid.position_to_time(float(number + plan.first_bar - 1))) * 30.0


def _region(plan, first: int, last: int) -> tuple[float, float]:
    return np.ceil(_bar_frame(plan, first - 1) - 1e-6), np.floor(_bar_frame(plan, last + 2) + 1e-6)


@pytest.mark.parametrize("rig", ["standard", "mixamo"])
def test_direct_operators_keep_keys_outside_and_undo(scene, tmp_path, tiny_model, rig):
    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature(with_mannequin=False) if rig == "standard" else mixamo_tpose()
    scene.machinedancing.target = obj
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    action = obj.animation_data.action
    # the plan is kept with the action and read back
    assert directing.PLAN_PROPERTY in action and json.loads(action[directing.PLAN_PROPERTY])["version"] == 1
    _, plan, motion, zero = directing.read_direction(obj)
    assert zero == 1 and plan.num_bars >= BARS and motion.bones.shape[0] > 100
    # a hand edit well outside the range
    fc = max((f for f in keyframes.action_fcurves(action, obj) if f.data_path.endswith("rotation_quaternion")),
             key=lambda f: len(f.keyframe_points))
    late = [kp for kp in fc.keyframe_points if kp.co[0] > _bar_frame(plan, 12)]
    late[0].co[1] += 0.05
    late[0].handle_left[1] += 0.05
    late[0].handle_right[1] += 0.05
    fc.update()
    before = _points(obj)
    # Redo bars 5-7 (the preview range)
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = int(_bar_frame(plan, 5)) + 1, int(_bar_frame(plan, 8)) - 1
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.machinedancing.direct_redo() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Redo bars")
    after = _points(obj)
    lo, hi = _region(plan, 5, 7)
    assert _outside(after, lo, hi) == _outside(before, lo, hi)                 # the hand edit included
    assert _inside(after, lo, hi) != _inside(before, lo, hi)
    new_plan = directing.read_direction(obj)[1]
    idx = [plan.index_of(n) for n in (5, 6, 7)]
    assert np.all(new_plan.rendering.vocab[idx] != plan.rendering.vocab[idx])
    # undo: the action exactly as before, plan included
    name = obj.name
    bpy.ops.ed.undo()
    obj, scene = bpy.data.objects[name], bpy.context.scene
    assert _points(obj) == before
    assert directing.read_direction(obj)[1].to_json() == plan.to_json()
    # lock bars 5-7, then redo bars 3-9: 5-7 keep their moves
    assert bpy.ops.machinedancing.direct_lock(lock=True) == {"FINISHED"}
    assert _points(obj) == before                                             # a lock keys nothing
    scene.frame_preview_start, scene.frame_preview_end = int(_bar_frame(plan, 3)) + 1, int(_bar_frame(plan, 10)) - 1
    assert bpy.ops.machinedancing.direct_redo() == {"FINISHED"}
    locked = directing.read_direction(obj)[1]
    assert np.array_equal(locked.rendering.vocab[idx], plan.rendering.vocab[idx])
    assert locked.locked[idx].all() and directing.locked_text(locked) == "5–7"
    # mirror bar 12 (the playhead), copy bars 2-3 to bar 13
    scene.use_preview_range = False
    before = _points(obj)
    scene.frame_set(int(_bar_frame(plan, 12)) + 5)
    bpy.ops.ed.undo_push(message="before mirror")
    assert bpy.ops.machinedancing.direct_mirror() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Mirror bars")
    lo, hi = _region(plan, 12, 12)
    assert _outside(_points(obj), lo, hi) == _outside(before, lo, hi)
    assert _inside(_points(obj), lo, hi) != _inside(before, lo, hi)
    bpy.ops.ed.undo()                                                         # undo, then redo the mirror
    obj, scene = bpy.data.objects[name], bpy.context.scene
    assert _points(obj) == before
    bpy.ops.ed.redo()
    obj, scene = bpy.data.objects[name], bpy.context.scene
    assert _outside(_points(obj), lo, hi) == _outside(before, lo, hi)
    assert directing.read_direction(obj)[1].rendering.mirror[plan.index_of(12)]
    before = _points(obj)
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = int(_bar_frame(plan, 2)) + 1, int(_bar_frame(plan, 4)) - 1
    scene.frame_set(int(_bar_frame(plan, 13)) + 2)
    assert bpy.ops.machinedancing.direct_copy() == {"FINISHED"}
    lo, hi = _region(plan, 13, 14)
    assert _outside(_points(obj), lo, hi) == _outside(before, lo, hi)
    copied = directing.read_direction(obj)[1]
    assert list(copied.rendering.vocab[[plan.index_of(13), plan.index_of(14)]]) == \
        list(copied.rendering.vocab[[plan.index_of(2), plan.index_of(3)]])
    # the alternatives list: ranked, distinct vocabularies with a strip each; choosing one dances it
    from machinedancing.blender.direct_operators import _candidate_items

    listed = _candidate_items(None, bpy.context)
    vocabs = [int(i[0]) for i in listed]
    assert len(set(vocabs)) == len(vocabs) >= 2 and all(v >= 0 for v in vocabs)
    pick = next(v for v in vocabs if v != copied.rendering.vocab[plan.index_of(2)])
    assert bpy.ops.machinedancing.direct_choose(vocab=str(pick)) == {"FINISHED"}
    assert directing.read_direction(obj)[1].rendering.vocab[plan.index_of(2)] == pick


def test_direct_without_a_plan_says_what_to_do(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature(with_mannequin=False)
    scene.machinedancing.target = obj
    with pytest.raises(RuntimeError, match="generate a dance first"):
        bpy.ops.machinedancing.direct_redo()


def test_the_panel_shows_the_direct_part_with_its_range_and_locks(scene, tmp_path, tiny_model):
    from types import SimpleNamespace

    from layout_recorder import RecordingLayout

    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature(with_mannequin=False)
    scene.machinedancing.target = obj

    def draw():
        layout = RecordingLayout()
        bpy.types.VIEW3D_PT_machinedancing.draw(SimpleNamespace(layout=layout), bpy.context)
        return layout

    assert any("Generate a dance" in t for t in draw().texts())
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    plan = directing.read_direction(obj, motion=False)[1]
    scene.frame_set(int(_bar_frame(plan, 6)) + 3)
    assert bpy.ops.machinedancing.direct_lock(lock=True) == {"FINISHED"}
    main = draw()
    ops = [c["idname"] for c in main.calls("operator")]
    assert {"machinedancing.direct_redo", "machinedancing.direct_lock", "machinedancing.direct_copy",
            "machinedancing.direct_mirror"} <= set(ops)
    assert "Bar 6 (playhead)" in main.texts() and "Locked: 6" in main.texts()
    assert [c["menu"] for c in main.calls("menu")] == ["MACHINEDANCING_MT_direct_alternatives"]
    # the locked bar's marker says so; unlocking and undo put the names back
    def names():
        return [m.name for m in markers.beat_markers(scene)]

    assert [n for n in names() if n.endswith(markers.LOCK_MARK)] == ["Bar 6 (locked)"]
    bpy.ops.ed.undo_push(message="locked")
    assert bpy.ops.machinedancing.direct_lock(lock=False) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="unlocked")
    assert not any(n.endswith(markers.LOCK_MARK) for n in names()) and "Bar 6" in names()
    assert "No bar locked" in draw().texts()
    bpy.ops.ed.undo()
    scene = bpy.context.scene
    assert [n for n in names() if n.endswith(markers.LOCK_MARK)] == ["Bar 6 (locked)"]
    assert "Locked: 6" in draw().texts()
    assert markers.markers_to_grid(scene, time_zero_frame=1).num_bars == plan.grid().num_bars   # still read
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}              # a new dance: nothing locked
    assert not any(n.endswith(markers.LOCK_MARK) for n in names())


def test_the_alternatives_menu_shows_a_thumbnail_of_each_move(scene, tmp_path, tiny_model):
    from types import SimpleNamespace

    from layout_recorder import RecordingLayout
    from machinedancing.blender import direct_previews
    from machinedancing.blender.direct_operators import _candidate_items, ranked_alternatives
    from machinedancing.core.directing import move_picture
    from machinedancing.core.pipeline import resolve_model

    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature(with_mannequin=False)
    scene.machinedancing.target = obj
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    plan = directing.read_direction(obj, motion=False)[1]
    scene.frame_set(int(_bar_frame(plan, 9)) + 3)
    layout = RecordingLayout()
    bpy.types.MACHINEDANCING_MT_direct_alternatives.draw(SimpleNamespace(layout=layout), bpy.context)
    number, now, model, ranked = ranked_alternatives(bpy.context)
    assert number == 9 and now == plan.rendering.vocab[plan.index_of(9)] and len(ranked) >= 2
    icons = layout.calls("template_icon")
    buttons = [c for c in layout.calls("operator") if c["idname"] == "machinedancing.direct_choose"]
    assert len(icons) == len(buttons) == len(ranked)                           # a thumbnail above each move
    assert [b["depress"] for b in buttons] == [c.vocab == now for c in ranked]
    model = resolve_model(tiny_model[0])
    for c, icon in zip(ranked, icons):
        preview = direct_previews.move_preview(model, c.vocab)
        assert icon["icon_value"] == preview.icon_id and icon["scale"] > 1
        assert tuple(preview.image_size) == (96, 96)
        pixels = np.array(preview.image_pixels_float[:], dtype=np.float32).reshape(96, 96, 4)[::-1]
        np.testing.assert_allclose(pixels, move_picture(model, c.vocab), atol=0.5 / 255 + 1e-6)   # bytes; upright
    first, second = (np.array(direct_previews.move_preview(model, c.vocab).image_pixels_float[:]) for c in ranked[:2])
    assert np.abs(first - second).mean() > 1e-3
    # the search list of the choose operator carries the same icons; choosing from the menu dances it
    items = _candidate_items(None, bpy.context)
    assert [(int(i[0]), i[3]) for i in items] == [(c.vocab, direct_previews.move_icon(model, c.vocab)) for c in ranked]
    pick = next(c.vocab for c in ranked if c.vocab != now)
    assert bpy.ops.machinedancing.direct_choose(vocab=str(pick)) == {"FINISHED"}
    assert directing.read_direction(obj, motion=False)[1].rendering.vocab[plan.index_of(9)] == pick
    # drawn once per model and vocabulary, freed on unregister
    names = set(direct_previews._collection().keys())
    assert {direct_previews.preview_name(model, c.vocab) for c in ranked} <= names
    direct_previews.free()
    assert direct_previews._COLLECTION is None
    assert direct_previews.move_preview(model, pick).image_size[0] == 96


def test_the_joins_in_blender_are_as_smooth_as_the_dance_was(scene, tmp_path, tiny_model):
    """What the armature plays (Blender's own evaluation, IK included) around a redo: the jerk over
    the fades and at the region's two edges against the old action's there (the synthetic song's motifs
    jerk where the fades fall, so the real songs' ratio to the inside is measured in the notes)."""
    from machinedancing.core import directing as core_directing
    from machinedancing.core.evaluation import metrics
    from machinedancing.core.evaluation.direct_measures import splice_jerk
    from machinedancing.core.evaluation.structure_measures import DanceJoints

    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature(with_mannequin=False)
    scene.machinedancing.target = obj
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    _, plan, _, zero = directing.read_direction(obj, motion=False)
    lo, hi = plan.index_of(6), plan.index_of(9)
    a, b = int(plan.bars[lo]), int(plan.bars[hi])
    first, last = core_directing.region_frames(plan.grid(), a, b, core_directing.song_frames(plan))
    f0, f1 = zero + first - 20, zero + last + 20
    bones = [pb.name for pb in obj.pose.bones]

    def joints():
        out = []
        for f in range(f0, f1 + 1):
            scene.frame_set(f)
            out.append([tuple(obj.matrix_world @ obj.pose.bones[n].head) for n in bones])
        return np.array(out) / 0.08                                          # MMD units

    old = joints()
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = int(_bar_frame(plan, 6)) + 1, int(_bar_frame(plan, 10)) - 1
    assert bpy.ops.machinedancing.direct_redo() == {"FINISHED"}
    new = joints()
    assert np.abs(new - old).max() > 0.3                                      # the bars changed
    times = (np.arange(f0, f1 + 1) - zero) / 30.0
    joins, inside = splice_jerk(DanceJoints(times, new), plan.grid(), a, b)
    own_joins, own_inside = splice_jerk(DanceJoints(times, old), plan.grid(), a, b)
    assert joins <= 1.5 * own_joins, (joins, own_joins, inside, own_inside)
    jerk_new, jerk_old = metrics.jerk(new, 30.0), metrics.jerk(old, 30.0)
    mid = np.arange(jerk_new.size) + f0 + 1.5                                 # sample i spans frames i .. i + 3
    for edge in (zero + first, zero + last):                                 # the boundary segments
        near = np.abs(mid - edge) <= 6
        assert jerk_new[near].mean() <= 1.5 * jerk_old[near].mean(), edge
    # no kick at a join: its peak within the old dance's own (a cut instead of the fades: 2.2 x)
    p = np.asarray(plan.grid().time_to_position((mid - zero) / 30.0), dtype=float)
    fades = ((p >= a + core_directing.LEFT_FADE[0]) & (p < a + core_directing.LEFT_FADE[1])) | \
        ((p >= b + core_directing.RIGHT_FADE[0]) & (p < b + core_directing.RIGHT_FADE[1]))
    assert jerk_new[fades].max() <= 1.5 * jerk_old.max(), (jerk_new[fades].max(), jerk_old.max())
