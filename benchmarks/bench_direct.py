# SPDX-License-Identifier: GPL-3.0-or-later
"""Directing a dance (issue 22): each operation on 8 bars of a 3-minute song, warm.

The song is chaos_god (3:04, its reference beats) from ../shared/data/music when present, else the
3-minute song of ``bench_model``.  Warm: the model, the song's music (``directing.SongMusic``, what
the panel keeps while the user directs) and the previous VMD in memory; an operation is the new plan
plus the splice of its region into the VMD (``directing.splice``) and the VMD's bytes.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks.bench_model import _model_path, _song_3min
from benchmarks.common import best_cpu_of, best_of, shared_data_dir

_WORK = Path(tempfile.gettempdir()) / "machinedancing-bench-direct"


def _song():
    shared = shared_data_dir()
    if shared is not None and (shared / "music" / "chaos_god.ogg").is_file():
        return shared / "music" / "chaos_god.ogg", shared / "music" / "chaos_god.beats.txt"
    return _song_3min(), None


def bench_direct_8_bars() -> dict:
    """redo, set, copy and mirror of 8 bars (9-16) of a 3-minute song, warm."""
    from machinedancing.core import directing, pipeline
    from machinedancing.core.model.dance_plan import file_digest
    from machinedancing.core.motion.vmd_file import serialize_vmd

    song, beats = _song()
    model = pipeline.resolve_model(_model_path())
    dance = pipeline.generate_dance(song, beats=beats, model=model)
    plan = directing.plan_of_dance(dance, model, file_digest(song),
                                   directing.settings_of(seed=0, variation=0.0, beat_accent=dance.beat_accent))
    old = pipeline.dance_to_vmd(dance)
    music_s = best_of(lambda: directing.SongMusic.of_file(song, plan, model), repeat=1)
    music = directing.SongMusic.of_file(song, plan, model)
    lo, hi = directing.parse_range("9-16", plan)
    dest, _ = directing.parse_range("25", plan)
    choice = directing.candidates(plan, music, lo + 3)[1].vocab
    operations = {
        "redo 9-16": lambda: directing.redo(plan, music, lo, hi, seed=5),
        "set 12": lambda: directing.set_vocabulary(plan, lo + 3, choice, model),
        "copy 9-16:25": lambda: directing.copy_bars(plan, lo, hi, dest),
        "mirror 9-16": lambda: directing.mirror_bars(plan, lo, hi),
    }
    out = {}
    for name, make in operations.items():
        def op():
            serialize_vmd(directing.splice(old, plan, make(), model))
        op()                                                         # warm up
        out[f"{name}, warm (s)"] = best_of(op, repeat=3)
        out[f"  {name}, CPU (s)"] = best_cpu_of(op, repeat=3)
    out["candidates of one bar (s)"] = best_of(lambda: directing.candidates(plan, music, lo + 3), repeat=3)
    out["the song's music for directing, once (s)"] = music_s
    out["bars of the song"] = int(plan.num_bars)
    out["song seconds"] = float(dance.duration)
    return out


def bench_direct_in_blender() -> dict:
    """Redo and mirror of 8 bars (9-16) of the same song in Blender, warm: the operators on the standard
    armature after Generate Dance (the splice, the F-curves of the region rewritten, the tracks and the
    plan stored on the action).  Each operation is timed after a first one has read the song's music."""
    import bpy
    import numpy as np

    from benchmarks.bench_blender import _fresh_scene
    from machinedancing.blender import directing as blender_directing, markers
    from machinedancing.blender.armature import create_standard_armature
    from machinedancing.core import directing
    from machinedancing.core.music.beats import read_beats_file

    song, beats = _song()
    if beats is None:
        return {"skipped: the shared songs are not beside the project": 0.0}
    scene = _fresh_scene()
    scene.render.fps, scene.render.fps_base = 30, 1.0
    st = scene.machinedancing
    st.music_source, st.audio_file, st.audio_start_frame = "FILE", str(song), 1
    st.model_file = str(_model_path())
    markers.grid_to_markers(scene, read_beats_file(beats), time_zero_frame=1)
    obj = create_standard_armature(with_mannequin=False)
    st.target = obj
    assert bpy.ops.machinedancing.generate_dance() == {"FINISHED"}
    _, plan, _, zero = blender_directing.read_direction(obj, motion=False)
    grid = plan.grid()
    lo, hi = directing.parse_range("9-16", plan)
    a, b = int(plan.bars[lo]), int(plan.bars[hi])
    scene.use_preview_range = True
    scene.frame_preview_start = int(np.ceil(zero + grid.position_to_time(a) * 30)) + 1
    scene.frame_preview_end = int(np.floor(zero + grid.position_to_time(b + 1) * 30)) - 1
    seeds = iter(range(5, 10_000))

    def redo():
        st.seed = next(seeds)
        assert bpy.ops.machinedancing.direct_redo() == {"FINISHED"}

    def mirror():
        assert bpy.ops.machinedancing.direct_mirror() == {"FINISHED"}

    redo()                                                              # reads the song's music once
    return {"Blender: redo 9-16, warm (s)": best_of(redo, repeat=3),
            "Blender: mirror 9-16, warm (s)": best_of(mirror, repeat=3)}
