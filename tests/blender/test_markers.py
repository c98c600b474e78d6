# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat markers <-> beat grids, and the Detect beats operator."""
import numpy as np
import pytest

import bpy

from machinedancing.blender import markers
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.errors import BeatGridError
from songs import add_sound_strip, write_song


def _grid(bars=4, bpm=120.0, start=0.5):
    k = np.arange(4 * bars + 1)
    return BeatGrid(start + k * 60.0 / bpm, k / 4.0)


def test_markers_name_downbeats_and_read_back(scene):
    grid = _grid(bars=4)
    n = markers.grid_to_markers(scene, grid, time_zero_frame=11, fps=30.0)
    assert n == 17
    names = [m.name for m in markers.beat_markers(scene)]
    assert names[:6] == ["Bar 1", "1.2", "1.3", "1.4", "Bar 2", "2.2"] and names[-1] == "Bar 5"
    frames = [m.frame for m in markers.beat_markers(scene)]
    assert frames[0] == 11 + 15 and frames[4] == 11 + 15 + 60
    back = markers.markers_to_grid(scene, time_zero_frame=11, fps=30.0)
    np.testing.assert_allclose(back.positions, grid.positions)
    assert np.abs(back.times - grid.times).max() <= 0.5 / 30.0 + 1e-9


def test_user_edits_are_honoured(scene):
    markers.grid_to_markers(scene, _grid(bars=4), time_zero_frame=1, fps=30.0)
    scene.timeline_markers.new("my note", frame=500)         # not a beat of ours: kept by Detect beats
    for m in list(scene.timeline_markers):
        if m.name == "2.3":
            scene.timeline_markers.remove(m)                  # a deleted beat
        elif m.name == "Bar 3":
            m.frame += 2                                      # a moved downbeat
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    bar3 = grid.times[np.flatnonzero(np.isclose(grid.positions, 2.0))[0]]
    assert bar3 == pytest.approx((1 + 15 + 120 + 2 - 1) / 30.0)
    # bar 2 has three beats left: evenly placed thirds
    in_bar2 = grid.positions[(grid.positions >= 1) & (grid.positions < 2)]
    np.testing.assert_allclose(in_bar2, [1.0, 1 + 1 / 3, 1 + 2 / 3])
    # the user's marker at 500 is a beat too (after the last bar): re-detection keeps it
    markers.grid_to_markers(scene, _grid(bars=3), time_zero_frame=1, fps=30.0)
    assert "my note" in [m.name for m in scene.timeline_markers]
    assert len(scene.timeline_markers) == 13 + 1


def test_unnamed_markers_are_beats_with_every_fourth_a_downbeat(scene):
    for i in range(13):
        scene.timeline_markers.new(f"F_{i:02d}", frame=1 + 15 * i)
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    np.testing.assert_allclose(grid.positions, np.arange(13) / 4.0)


def test_fewer_than_two_bars_says_what_to_do(scene):
    for i in range(6):
        scene.timeline_markers.new(f"x{i}", frame=1 + 15 * i)
    with pytest.raises(BeatGridError, match="two bars.*Detect beats"):
        markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)


def test_detect_beats_operator_honours_the_strip_start(scene, tmp_path):
    true = write_song(tmp_path / "song.wav", bpm=120.0, bars=8)
    add_sound_strip(scene, tmp_path / "song.wav", frame_start=21)
    assert bpy.ops.machinedancing.detect_beats() == {"FINISHED"}
    bars = [m for m in markers.beat_markers(scene) if m.name.startswith("Bar")]
    assert len(bars) >= 7
    true_bar_frames = 21 + true.bar_starts() * 30.0
    got = np.array([m.frame for m in bars], dtype=float)
    # every detected bar start is on a true bar start (within 2 frames)
    assert np.min(np.abs(got[:, None] - true_bar_frames[None, :]), axis=1).max() <= 2.0
    grid = markers.markers_to_grid(scene, time_zero_frame=21, fps=30.0)
    assert grid.num_bars >= 6


def test_detect_beats_from_a_file(scene, tmp_path):
    true = write_song(tmp_path / "song.wav", bpm=126.0, bars=8, seed=3)
    st = scene.machinedancing
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(tmp_path / "song.wav"), 31
    assert bpy.ops.machinedancing.detect_beats() == {"FINISHED"}
    grid = markers.markers_to_grid(scene, time_zero_frame=31, fps=30.0)
    # each detected beat lies on a true beat (within a frame and a half)
    assert np.min(np.abs(grid.times[:, None] - true.times[None, :]), axis=1).max() <= 1.5 / 30.0
    assert grid.num_bars >= 6


def test_a_packed_sound_is_read_from_a_temporary_copy_removed_afterwards(scene, tmp_path, system_temp):
    from machinedancing.blender.operator_support import sound_file

    write_song(tmp_path / "packed song.wav", bars=2)
    data = (tmp_path / "packed song.wav").read_bytes()
    sound = bpy.data.sounds.load(str(tmp_path / "packed song.wav"))
    sound.pack()
    (tmp_path / "packed song.wav").unlink()       # only the .blend holds it now
    with sound_file(sound) as path:
        assert path.read_bytes() == data and path.name == "packed song.wav"
        assert system_temp in path.parents
    assert not path.exists() and list(system_temp.iterdir()) == []
    with pytest.raises(RuntimeError, match="stop"):   # a failure while it is used removes it too
        with sound_file(sound) as path:
            raise RuntimeError("stop")
    assert list(system_temp.iterdir()) == []


def test_detect_beats_from_a_packed_sound_strip_leaves_no_temporary_file(scene, tmp_path, system_temp):
    true = write_song(tmp_path / "song.wav", bpm=120.0, bars=8)
    strip = add_sound_strip(scene, tmp_path / "song.wav", frame_start=21)
    strip.sound.pack()
    (tmp_path / "song.wav").unlink()
    assert bpy.ops.machinedancing.detect_beats() == {"FINISHED"}
    bars = np.array([m.frame for m in markers.beat_markers(scene) if m.name.startswith("Bar")], dtype=float)
    assert len(bars) >= 7
    assert np.min(np.abs(bars[:, None] - (21 + true.bar_starts() * 30.0)[None, :]), axis=1).max() <= 2.0
    assert list(system_temp.iterdir()) == []


# --------------------------------------------------------------------------- corrections

def _marks(scene):
    return [(m.frame, m.name) for m in markers.beat_markers(scene)]


def _four_bars(scene, start=1):
    """Beat markers of 4 bars at 120 BPM (a beat every 15 frames) from frame ``start`` + 15."""
    scene.machinedancing.music_source, scene.machinedancing.audio_start_frame = "FILE", start
    markers.grid_to_markers(scene, _grid(bars=4), time_zero_frame=start, fps=30.0)


def test_halve_tempo_keeps_beats_1_and_3_and_joins_bars(scene):
    _four_bars(scene)
    before = _marks(scene)
    assert bpy.ops.machinedancing.halve_tempo() == {"FINISHED"}
    after = _marks(scene)
    assert [f for f, _ in after] == [f for f, _ in before][::2]             # every other beat, same frames
    assert [n for _, n in after] == ["Bar 1", "1.2", "1.3", "1.4", "Bar 2", "2.2", "2.3", "2.4", "Bar 3"]
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    assert grid.tempo_bpm() == pytest.approx(60.0) and grid.num_bars == 2


def test_double_tempo_adds_a_beat_between_every_two(scene):
    _four_bars(scene)
    before = _marks(scene)
    assert bpy.ops.machinedancing.double_tempo() == {"FINISHED"}
    after = _marks(scene)
    frames = [f for f, _ in after]
    assert frames[::2] == [f for f, _ in before] and len(after) == 2 * len(before) - 1
    assert all(b - a in (7, 8) for a, b in zip(frames[:-1], frames[1:]))   # 7.5 frames, rounded
    assert [n for _, n in after][:5] == ["Bar 1", "1.2", "1.3", "1.4", "Bar 2"]
    assert markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0).num_bars == 8
    assert bpy.ops.machinedancing.halve_tempo() == {"FINISHED"}               # and back
    assert _marks(scene) == before


def test_shift_bars_renames_the_markers_and_back(scene):
    _four_bars(scene)
    before = _marks(scene)
    assert bpy.ops.machinedancing.shift_bars(beats=1) == {"FINISHED"}
    after = _marks(scene)
    assert [f for f, _ in after] == [f for f, _ in before]
    bars = [f for f, n in after if n.startswith("Bar")]
    assert bars == [f + 15 for f, n in before if n.startswith("Bar")][:-1]   # the last one ran off the end
    assert bpy.ops.machinedancing.shift_bars(beats=-1) == {"FINISHED"}
    assert _marks(scene) == before


def test_shift_bars_from_the_current_frame_lengthens_one_bar(scene):
    _four_bars(scene)
    before_bars = [f for f, n in _marks(scene) if n.startswith("Bar")]       # 16, 76, 136, 196, 256
    scene.frame_current = 130
    assert bpy.ops.machinedancing.shift_bars(beats=1, from_current_frame=True) == {"FINISHED"}
    bars = [f for f, n in _marks(scene) if n.startswith("Bar")]
    assert bars[:2] == before_bars[:2] and bars[2:] == [f + 15 for f in before_bars[2:-1]]
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    assert np.diff(grid.bar_starts()).round(3).tolist()[:3] == [2.0, 2.5, 2.0]    # bar 2 has five beats


def test_corrections_rename_user_markers_and_drop_duplicates(scene):
    _four_bars(scene)
    for m in scene.timeline_markers:
        if m.name == "1.3":
            m.name = "clap"                                           # a user's name: still a beat
    scene.timeline_markers.new("Bar 9", frame=16)                     # a duplicate on the first beat
    assert bpy.ops.machinedancing.shift_bars(beats=-1) == {"FINISHED"}
    names = [n for _, n in _marks(scene)]
    assert "clap" not in names and len(names) == 17 and len(set(f for f, _ in _marks(scene))) == 17


def test_corrections_undo_restores_the_markers(scene):
    assert {"REGISTER", "UNDO"} <= set(bpy.types.MACHINEDANCING_OT_halve_tempo.bl_options)
    _four_bars(scene)
    before = _marks(bpy.context.scene)
    for op, kwargs in ((bpy.ops.machinedancing.halve_tempo, {}), (bpy.ops.machinedancing.double_tempo, {}),
                       (bpy.ops.machinedancing.shift_bars, {"beats": 1})):
        bpy.ops.ed.undo_push(message="before")
        assert op(**kwargs) == {"FINISHED"}
        bpy.ops.ed.undo_push(message="correction")
        assert _marks(bpy.context.scene) != before
        bpy.ops.ed.undo()
        assert _marks(bpy.context.scene) == before


def test_half_a_beat_later_from_the_playhead_and_undo(scene):
    _four_bars(scene)                                   # a beat every 15 frames from frame 16
    before = _marks(bpy.context.scene)
    bpy.context.scene.frame_current = 130
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.machinedancing.shift_half_beat(direction=1) == {"FINISHED"}
    bpy.ops.ed.undo_push(message="half a beat later")
    after = _marks(bpy.context.scene)
    assert len(after) == len(before)
    for (f0, n0), (f1, n1) in zip(before, after):
        assert n1 == n0                                 # the bars move with the beats
        assert f1 - f0 == 0 if f0 < 130 else f1 - f0 in (7, 8)     # 7.5 frames, rounded, from the playhead on
    grid = markers.markers_to_grid(bpy.context.scene, time_zero_frame=1, fps=30.0)
    assert grid.num_bars == 4
    assert bpy.ops.machinedancing.shift_half_beat(direction=-1) == {"FINISHED"}      # and back, within the
    bpy.ops.ed.undo_push(message="half a beat earlier")                              # frame of rounding
    back = _marks(bpy.context.scene)
    assert [n for _, n in back] == [n for _, n in before]
    assert max(abs(f1 - f0) for (f0, _), (f1, _) in zip(before, back)) <= 1
    bpy.ops.ed.undo()                                   # Ctrl+Z: exactly the state after the first shift
    assert _marks(bpy.context.scene) == after
    bpy.ops.ed.undo()
    assert _marks(bpy.context.scene) == before


def test_unsure_beats_are_marked_and_read_back(scene):
    grid = _grid(bars=4)
    unsure = np.zeros(grid.num_beats, bool)
    unsure[4:7] = True                                  # Bar 2, 2.2, 2.3
    markers.grid_to_markers(scene, grid, time_zero_frame=1, fps=30.0, unsure=unsure)
    names = [m.name for m in markers.beat_markers(scene)]
    assert names[3:8] == ["1.4", "Bar 2?", "2.2?", "2.3?", "2.4"]
    back = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)   # 'Bar 2?' still starts a bar
    np.testing.assert_allclose(back.positions, grid.positions)
    assert [m.name for m in markers.unsure_markers(scene)] == ["Bar 2?", "2.2?", "2.3?"]
    scene.machinedancing.music_source, scene.machinedancing.audio_start_frame = "FILE", 1
    assert bpy.ops.machinedancing.shift_bars(beats=1) == {"FINISHED"}     # a correction keeps the '?'
    assert [m.name for m in markers.unsure_markers(scene)] == ["1.4?", "Bar 2?", "2.2?"]
    markers.grid_to_markers(scene, grid, time_zero_frame=1, fps=30.0)    # Detect beats again replaces them all
    assert markers.unsure_markers(scene) == [] and len(scene.timeline_markers) == grid.num_beats


def test_detect_beats_marks_the_stretch_it_is_unsure_of(scene, tmp_path):
    import soundfile

    from machinedancing.core.music import synth

    y, sr, truth = synth.synthesize_rock_song(bpm=140.0, bars=40, parts=synth.RockParts(hats=0.5), seed=2,
                                              without_drums=(16, 28))
    soundfile.write(tmp_path / "rock.wav", y, sr)
    st = scene.machinedancing
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(tmp_path / "rock.wav"), 1
    assert bpy.ops.machinedancing.detect_beats() == {"FINISHED"}
    unsure = np.array([m.frame for m in markers.unsure_markers(scene)], dtype=float)
    lo, hi = 1 + 30.0 * truth.bar_starts()[16], 1 + 30.0 * truth.bar_starts()[28]
    assert len(unsure) > 20 and lo <= unsure.min() and unsure.max() <= hi   # only where the drums stop
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    assert np.abs(grid.times[:, None] - truth.times[None, :]).min(axis=1).max() <= 1.5 / 30.0


def test_corrections_without_markers_say_what_to_do_and_change_nothing(scene, snapshot):
    before = snapshot()
    for op in (bpy.ops.machinedancing.halve_tempo, bpy.ops.machinedancing.double_tempo,
               bpy.ops.machinedancing.shift_bars, bpy.ops.machinedancing.shift_half_beat):
        with pytest.raises(RuntimeError, match="Detect beats"):
            op()
        assert snapshot() == before


def test_detect_beats_reads_a_song_libsndfile_cannot_without_librosa(scene, tmp_path, monkeypatch):
    """An AAC song in Matroska: decoded by Blender's own audio library, librosa not needed."""
    import sys

    aud = pytest.importorskip("aud")
    from machinedancing.core.music.synth import synthesize_song

    y, sr, true = synthesize_song(bpm=120.0, bars=8, sections=[0, 1], seed=0)
    path = tmp_path / "song.mka"
    try:
        aud.Sound.buffer(y.reshape(-1, 1).astype(np.float32), float(sr)).write(
            str(path), sr, aud.CHANNELS_MONO, aud.FORMAT_S16, aud.CONTAINER_MATROSKA, aud.CODEC_AAC, 160000, 0)
    except Exception as exc:                      # a build of Blender's audio library without encoders
        pytest.skip(f"aud cannot write AAC here ({exc})")
    monkeypatch.setitem(sys.modules, "librosa", None)
    st = scene.machinedancing
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(path), 1
    assert bpy.ops.machinedancing.detect_beats() == {"FINISHED"}
    grid = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)
    # every beat found, a constant AAC encoder delay (priming samples, < 0.1 s) after the true one
    d = grid.times[:, None] - true.times[None, :]
    errors = d[np.arange(len(grid.times)), np.abs(d).argmin(axis=1)]
    delay = np.median(errors)
    assert 0.0 <= delay < 0.1 and np.abs(errors - delay).max() <= 1.5 / 30.0 and len(grid.times) >= 30


def test_locked_bars_are_named_and_survive_the_corrections(scene):
    grid = _grid(bars=4)
    unsure = np.zeros(grid.num_beats, bool)
    unsure[4] = True                                    # Bar 2?
    markers.grid_to_markers(scene, grid, time_zero_frame=1, fps=30.0, unsure=unsure)
    bar = {n: f for f, n in _marks(scene)}
    assert markers.mark_locked_bars(scene, [bar["Bar 2?"], bar["Bar 3"] + 1]) == 2   # within a frame
    names = [m.name for m in markers.beat_markers(scene)]
    assert "Bar 2? (locked)" in names and "Bar 3 (locked)" in names
    assert sum(n.endswith(markers.LOCK_MARK) for n in names) == 2          # bars only, not their beats
    assert all(markers.is_beat_marker_name(n) for n in names)
    back = markers.markers_to_grid(scene, time_zero_frame=1, fps=30.0)     # still bar starts
    np.testing.assert_allclose(back.positions, grid.positions)
    assert [m.name for m in markers.unsure_markers(scene)] == ["Bar 2? (locked)"]
    scene.machinedancing.music_source, scene.machinedancing.audio_start_frame = "FILE", 1
    assert bpy.ops.machinedancing.shift_bars(beats=1) == {"FINISHED"}      # the locked frames are beats now
    assert not any(m.name.endswith(markers.LOCK_MARK) for m in scene.timeline_markers)
    assert bpy.ops.machinedancing.shift_bars(beats=-1) == {"FINISHED"}
    markers.mark_locked_bars(scene, [bar["Bar 3"]])
    assert bpy.ops.machinedancing.double_tempo() == {"FINISHED"}            # Bar 3 is still a bar start there
    assert [n for f, n in _marks(scene) if f == bar["Bar 3"]][0].endswith(markers.LOCK_MARK)
    assert bpy.ops.machinedancing.halve_tempo() == {"FINISHED"}
    markers.grid_to_markers(scene, grid, time_zero_frame=1, fps=30.0)      # Detect beats again
    assert [n for f, n in _marks(scene) if f == bar["Bar 3"]] == ["Bar 3 (locked)"]
    assert markers.mark_locked_bars(scene, []) == 0
    assert not any(m.name.endswith(markers.LOCK_MARK) for m in scene.timeline_markers)
