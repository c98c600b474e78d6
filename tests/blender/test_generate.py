# SPDX-License-Identifier: GPL-3.0-or-later
"""The Generate dance operator: markers + a synthesised song + a model -> a new action."""
import numpy as np
import pytest

import bpy

from machinedancing.blender import keyframes, markers
from machinedancing.blender.armature import create_standard_armature
from machinedancing.blender.properties import sound_strips
from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import POSE_BONES
from rigs import MIXAMO_ROLES, mixamo_tpose, world_delta_rotations, world_directions
from songs import add_sound_strip, write_song


def _setup(scene, tmp_path, model_path, *, start=1, use_strip=False, bars=8):
    grid = write_song(tmp_path / "my song.wav", bpm=120.0, bars=bars, seed=5)
    if use_strip:
        add_sound_strip(scene, tmp_path / "my song.wav", frame_start=start)
    else:
        st = scene.machinedancing
        st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(tmp_path / "my song.wav"), start
    markers.grid_to_markers(scene, grid, time_zero_frame=start)
    st = scene.machinedancing
    st.model_source, st.model_file = "FILE", str(model_path)
    return grid


def _keys(obj):
    return {(fc.data_path, fc.array_index): [kp.co[0] for kp in fc.keyframe_points]
            for fc in keyframes.action_fcurves(obj.animation_data.action, obj)}


def test_generate_keys_every_frame_over_the_marker_range(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0], start=1)
    scene.machinedancing.key_density = "EVERY_FRAME"
    obj = create_standard_armature()
    first, last = markers.marker_frame_range(scene)
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    action = obj.animation_data.action
    assert action is not None and action.name == "my song"
    keys = _keys(obj)
    # 20 bones x 4 + the centre's location; the legs through IK: 4 target bones' location (every
    # frame) and rotation (one key), the 4 leg IK constraints keyed on
    ik = {k: v for k, v in keys.items() if "ＩＫ" in k[0] or k[0].endswith(".influence")}
    assert len(keys) == 83 + 4 * 7 + 4 and len(ik) == 4 * 7 + 4
    for k, frames in keys.items():
        if k[0].endswith((".influence", "ＩＫ\"].rotation_quaternion")):
            assert frames == [first], k
        else:
            assert frames == list(range(first, last + 1)), k
    # it moves
    scene.frame_set(first + 10)
    a = np.array(obj.pose.bones["左腕"].rotation_quaternion)
    scene.frame_set(first + 40)
    b = np.array(obj.pose.bones["左腕"].rotation_quaternion)
    assert np.abs(a - b).max() > 1e-3


def test_generate_honours_the_sound_strips_start_with_reduced_keys_on_beats(scene, tmp_path, tiny_model):
    """Reduced keys are the default: sparse, spanning the marker range from the strip's start,
    preferring beat markers and the frames half way between two, and the same dance as every frame."""
    _setup(scene, tmp_path, tiny_model[0], start=31, use_strip=True)
    assert scene.machinedancing.key_density == "REDUCED"
    obj = create_standard_armature()
    first, last = markers.marker_frame_range(scene)
    assert first >= 31
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    reduced = obj.animation_data.action
    keys = _keys(obj)
    beat = np.array(sorted(m.frame for m in scene.timeline_markers))
    on_grid = set(beat.tolist()) | set(np.round(0.5 * (beat[1:] + beat[:-1])).astype(int).tolist())
    inner = [f for frames in keys.values() for f in frames if first < f < last]
    for frames in keys.values():
        assert frames[0] == first and frames[-1] in (first, last)
    rotation_keys = [v for (path, i), v in keys.items() if path.endswith("rotation_quaternion") and i == 0]
    assert np.mean([len(v) for v in rotation_keys]) < 0.4 * (last - first + 1)
    # keys prefer beats and half-beats: well above how often keys placed at random land on them
    # (this tiny model's dance: 2.27x under σ² ≤ 0.003 and energy 0.5, 1.99x under σ² = 0.001
    # and 0.55; keys placed at random: 1x)
    chance = len([f for f in on_grid if first < f < last]) / max(1, last - first - 1)
    assert np.mean([f in on_grid for f in inner]) > 1.75 * chance
    scene.machinedancing.key_density = "EVERY_FRAME"
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    dense = obj.animation_data.action
    worst_angle = worst_move = 0.0
    for f in range(first, last + 1):
        poses = []
        for action in (reduced, dense):
            obj.animation_data.action = action
            scene.frame_set(f)
            q = np.array([tuple(obj.pose.bones[n].rotation_quaternion) for n in POSE_BONES])
            poses.append((q / np.linalg.norm(q, axis=-1, keepdims=True), np.array(obj.pose.bones["センター"].location)))
        dots = np.abs(np.sum(poses[0][0] * poses[1][0], axis=-1))
        worst_angle = max(worst_angle, float(np.degrees(2 * np.arccos(np.clip(dots, 0, 1))).max()))
        worst_move = max(worst_move, float(np.linalg.norm(poses[0][1] - poses[1][1])))
    assert worst_angle <= 1.0 + 1e-3, worst_angle                 # every bone within 1° of the dense dance
    assert worst_move <= 0.02 * 0.08 + 1e-6, worst_move         # the centre within 0.02 MMD units


def test_generating_twice_keeps_earlier_work(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature()
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    first = obj.animation_data.action.name
    first_keys = _keys(obj)
    scene.machinedancing.seed, scene.machinedancing.variation = 3, 0.5
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    second = obj.animation_data.action.name
    assert first != second and {first, second} <= set(bpy.data.actions.keys())
    kept = bpy.data.actions[first]
    assert kept.use_fake_user
    assert [(t.name, t.mute, t.strips[0].action) for t in obj.animation_data.nla_tracks] == [(first, True, kept)]
    from bpy_extras import anim_utils
    fcs = (anim_utils.action_get_channelbag_for_slot(kept, kept.slots[0]).fcurves
           if keyframes.SLOTTED_ACTIONS else kept.fcurves)
    assert {(fc.data_path, fc.array_index): [kp.co[0] for kp in fc.keyframe_points] for fc in fcs} == first_keys


def test_undo_restores_the_scene(scene, tmp_path, tiny_model):
    """Blender pushes an undo step around an UNDO operator run from the UI; headless bpy.ops
    does not, so the test pushes them: undo must bring back the scene from before."""
    assert {"REGISTER", "UNDO"} <= set(bpy.types.MACHINEDANCING_OT_generate_dance.bl_options)
    _setup(scene, tmp_path, tiny_model[0])
    create_standard_armature()
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Generate Dance")
    assert len(bpy.data.actions) == 1
    bpy.ops.ed.undo()
    obj = bpy.data.objects["MMD Standard"]
    assert obj.animation_data is None or obj.animation_data.action is None
    assert len(bpy.data.actions) == 0
    bpy.ops.ed.redo()
    assert bpy.data.objects["MMD Standard"].animation_data.action.name == "my song"


def test_tpose_mixamo_rig_gets_the_same_dance_directions(scene, tmp_path, tiny_model):
    _setup(scene, tmp_path, tiny_model[0])
    std = create_standard_armature(with_mannequin=False)
    rig = mixamo_tpose()
    for obj in (std, rig):
        scene.machinedancing.target = obj
        assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    first, last = markers.marker_frame_range(scene)
    roles = [r for r in MIXAMO_ROLES if r != "下半身"]
    legs = np.array(["足" in r or "ひざ" in r for r in roles])
    worst = np.zeros(len(roles))
    for f in range(first, last + 1, 9):
        scene.frame_set(f)
        d_std = world_directions(std, roles)
        d_rig = world_directions(rig, ["mixamorig:" + MIXAMO_ROLES[r] for r in roles])
        worst = np.maximum(worst, np.degrees(np.arccos(np.clip(np.sum(d_std * d_rig, -1), -1, 1))))
        hips = quat.angle_between(world_delta_rotations(std, ["下半身"]),
                                  world_delta_rotations(rig, ["mixamorig:Hips"]))
        worst[~legs] = np.maximum(worst[~legs], float(np.degrees(hips).max()))
    # the standard armature's legs go through its IK (targets within 0.1 u of the planted feet in the
    # air), Mixamo's are FK (within 1° of them)
    assert worst[~legs].max() < 2.0 and worst[legs].max() < 4.0, dict(zip(roles, worst.round(2)))
    assert not any("ＩＫ" in k[0] or k[0].endswith(".influence") for k in _keys(rig))


def test_generate_from_a_packed_sound_strip_leaves_no_temporary_file(scene, tmp_path, tiny_model, system_temp):
    _setup(scene, tmp_path, tiny_model[0], start=11, use_strip=True)
    sound = sound_strips(scene)[0].sound
    sound.pack()
    (tmp_path / "my song.wav").unlink()
    obj = create_standard_armature()
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    assert obj.animation_data.action.name == "my song"
    assert list(system_temp.iterdir()) == []


def _euler_modes(obj):
    """Some bones rotating by Euler angles, as a rig may have them."""
    for name, mode in (("左腕", "XYZ"), ("右ひざ", "ZXY"), ("頭", "AXIS_ANGLE")):
        obj.pose.bones[name].rotation_mode = mode


def _failing_key_writer(monkeypatch):
    def fail(fcurve, keys):
        raise RuntimeError("forced failure while writing keys")

    monkeypatch.setattr(keyframes, "write_keys", fail)


def test_a_failed_generate_leaves_rotation_modes_and_actions_as_they_were(scene, tmp_path, tiny_model,
                                                                          snapshot, monkeypatch):
    import pytest

    _setup(scene, tmp_path, tiny_model[0])
    obj = create_standard_armature()
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}     # an action to keep
    _euler_modes(obj)
    before = snapshot()
    _failing_key_writer(monkeypatch)
    with pytest.raises(RuntimeError, match="forced failure"):
        bpy.ops.machinedancing.generate_dance()
    assert snapshot() == before
    assert obj.pose.bones["左腕"].rotation_mode == "XYZ" and obj.animation_data.action.name == "my song"
    monkeypatch.undo()                                                 # and when it works, they rotate by quaternion
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    assert obj.pose.bones["左腕"].rotation_mode == "QUATERNION" == obj.pose.bones["頭"].rotation_mode


def test_train_model_operator_trains_saves_and_selects_the_model(scene, tiny_model, tmp_path):
    _model, folder = tiny_model
    out = tmp_path / "trained.npz"
    assert bpy.ops.machinedancing.train_model(directory=str(folder) + "/", filepath=str(out)) == {"FINISHED"}
    assert out.is_file()
    st = scene.machinedancing
    assert st.model_source == "FILE" and st.model_file == str(out)
    from machinedancing.core.model.model_file import load_model
    load_model(out)   # a model this add-on reads


def _manifest(path, data_dir, name="from the manifest"):
    """A training manifest naming the tiny model's dance + song (K and Kz fixed, as the fixture trains)."""
    path.write_text(f'data_dir = "{data_dir.as_posix()}"\nn_vocab = 3\nn_music = 2\n'
                    f'[[dance]]\nname = "{name}"\nvmd = "dance.vmd"\naudio = "dance.wav"\n', encoding="utf-8")
    return path


def _trained_from(model_path):
    from machinedancing.core.model.model_file import load_model

    training = load_model(model_path).metadata["training"]
    return training["source"], [d["name"] for d in training["dances"]]


def test_train_model_dialog_shows_manifests(scene):
    props = bpy.ops.machinedancing.train_model.get_rna_type().properties
    assert props["filter_glob"].default == "*.toml"
    assert {"directory", "filepath", "manifest"} <= set(props.keys())


def test_train_model_operator_trains_from_a_manifest(scene, tiny_model, tmp_path):
    """As the file dialog sets it (folder + the selected .toml), and as a script passes manifest=."""
    _model, folder = tiny_model
    manifest = _manifest(tmp_path / "train.toml", folder)
    text = manifest.read_text(encoding="utf-8")
    # the dialog: directory is the open folder, filepath the selected manifest; the model goes beside it
    assert bpy.ops.machinedancing.train_model(directory=str(tmp_path) + "/", filepath=str(manifest)) == {"FINISHED"}
    assert manifest.read_text(encoding="utf-8") == text              # the manifest is read, never overwritten
    out = tmp_path / "model.npz"
    assert _trained_from(out) == (str(manifest), ["from the manifest"])
    st = scene.machinedancing
    assert st.model_source == "FILE" and st.model_file == str(out)
    # a script: manifest= with a model file of its own
    out2 = tmp_path / "sub" / "named.npz"
    out2.parent.mkdir()
    assert bpy.ops.machinedancing.train_model(manifest=str(manifest), filepath=str(out2)) == {"FINISHED"}
    assert _trained_from(out2) == (str(manifest), ["from the manifest"]) and st.model_file == str(out2)


def test_train_model_dialog_on_a_folder_saves_beside_the_dances(scene, tiny_model, tmp_path):
    import shutil

    _model, folder = tiny_model
    dances = tmp_path / "dances"
    dances.mkdir()
    for name in ("dance.vmd", "dance.wav"):
        shutil.copy(folder / name, dances / name)
    # no file selected: the dialog gives the folder itself as filepath
    assert bpy.ops.machinedancing.train_model(directory=str(dances) + "/", filepath=str(dances) + "/") == {"FINISHED"}
    source, names = _trained_from(dances / "model.npz")
    assert source == str(dances) and names == ["dance"]
    # a name typed in the dialog is the model file
    assert bpy.ops.machinedancing.train_model(directory=str(dances) + "/",
                                              filepath=str(dances / "typed.npz")) == {"FINISHED"}
    assert _trained_from(dances / "typed.npz")[0] == str(dances)


def test_file_menus_offer_vmd_import_and_export(scene):
    from types import SimpleNamespace

    from layout_recorder import RecordingLayout
    from machinedancing.blender import operators

    assert operators.menu_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert operators.menu_export in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
    for func, idname in ((operators.menu_import, "machinedancing.import_vmd"),
                         (operators.menu_export, "machinedancing.export_vmd")):
        layout = RecordingLayout()
        func(SimpleNamespace(layout=layout), bpy.context)
        assert [c["idname"] for c in layout.calls("operator")] == [idname]


def test_generate_reports_its_progress(scene, tmp_path, tiny_model, capsys, monkeypatch):
    """Generation drives window_manager.progress_* (a no-op headless) and prints each stage with its share."""
    from machinedancing.blender import operators

    calls = []

    class RecordingWindowManager:
        def progress_begin(self, lo, hi):
            calls.append(("begin", lo, hi))

        def progress_update(self, value):
            calls.append(("update", value))

        def progress_end(self):
            calls.append(("end",))

    real = operators.progress_reporter

    def recording(context):
        from types import SimpleNamespace
        return real(SimpleNamespace(window_manager=RecordingWindowManager()))

    monkeypatch.setattr(operators, "progress_reporter", recording)
    _setup(scene, tmp_path, tiny_model[0])
    create_standard_armature()
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    assert calls[0] == ("begin", 0, 1000) and calls[-1] == ("end",)
    updates = [c[1] for c in calls if c[0] == "update"]
    assert len(updates) >= 3 and updates == sorted(updates) and updates[-1] >= 900
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("MachineDancing:")]
    assert any("writing keys" in ln for ln in lines)
    shares = [int(ln.split()[1].rstrip("%")) for ln in lines]
    assert shares == sorted(shares) and len(shares) >= 3


def test_beat_accent_changes_timing_between_beats_not_the_poses_on_them(scene, tmp_path, tiny_model):
    from machinedancing.core.model.beat_accent import DEFAULT_BEAT_ACCENT

    _setup(scene, tmp_path, tiny_model[0], start=1)
    settings = scene.machinedancing
    assert settings.beat_accent == pytest.approx(DEFAULT_BEAT_ACCENT)
    settings.key_density = "EVERY_FRAME"
    obj = create_standard_armature()
    first, last = markers.marker_frame_range(scene)
    frames = np.arange(first, last + 1)
    curves = []
    for accent in (0.0, 1.0):
        settings.beat_accent = accent
        assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
        fcs = keyframes.action_fcurves(obj.animation_data.action, obj)
        curves.append({(fc.data_path, fc.array_index): np.array([fc.evaluate(float(f)) for f in frames])
                       for fc in fcs})
    beat = np.isin(frames, [m.frame for m in scene.timeline_markers])
    assert beat.sum() >= 8
    # the feet are planted afterwards (the legs and the centre's height follow the whole dance's
    # contacts): the bones above the legs carry the model's poses
    from machinedancing.core.motion.foot_planting import LEG_BONES

    kept = [k for k in curves[0] if k[0].endswith("rotation_quaternion") and
            not any(f'"{b}"' in k[0] for b in LEG_BONES)]
    diff = np.max([np.abs(curves[0][k] - curves[1][k]) for k in kept], axis=0)   # (frames,)
    assert diff[beat].max() < 1e-4                   # beats map to beats: the same poses there
    assert diff[~beat].max() > 1e-3                  # the timing between them changed


def _rotations(obj, frames):
    out = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        out.append([list(obj.pose.bones[b].rotation_quaternion) for b in ("左腕", "右腕", "上半身")])
    return np.array(out)


def test_the_music_directs_settings_reach_the_dance_and_the_sections_show(scene, tmp_path):
    """The bundled model: Generate Dance fills the panel's sections ('A 1–8 · ...', bars as the markers name
    them); mirroring the repeats changes the dance at a repeat; both switches off give another dance."""
    st = scene.machinedancing
    grid = write_song(tmp_path / "my song.wav", bpm=120.0, bars=24, seed=5)
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(tmp_path / "my song.wav"), 1
    markers.grid_to_markers(scene, grid, time_zero_frame=1)
    st.key_density = "EVERY_FRAME"
    obj = create_standard_armature()
    assert st.sections == ""
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    parts = st.sections.split(" · ")
    assert parts and all(len(p.split()) == 2 and p.split()[0][0].isalpha() for p in parts)
    first = [int(p.split()[1].split("–")[0]) for p in parts]
    assert first[0] == 1 and first == sorted(first)
    frames = list(range(1, int(markers.marker_frame_range(scene)[1]), 7))
    same = _rotations(obj, frames)
    st.follow_repeats, st.follow_energy = False, False
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    off = _rotations(obj, frames)
    assert np.abs(same - off).max() > 1e-2
    st.follow_repeats, st.follow_energy, st.repeat_mode = True, True, "MIRROR"
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    mirrored = _rotations(obj, frames)
    assert np.abs(same - mirrored).max() > 1e-2
