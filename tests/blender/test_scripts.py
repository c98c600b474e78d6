# SPDX-License-Identifier: GPL-3.0-or-later
"""The headless scripts end to end (``python SCRIPT ARGS`` with the bpy module), their argument
handling under Blender's binary (``blender -b --python SCRIPT -- ARGS``), and bad input: one
clear line, exit code 2, nothing written.

Generation uses a small model trained on the synthetic choreography of tests/core (seconds),
so these tests do not depend on the bundled model -- except the demo test, which runs the demo
as ``python build.py demo`` does, with the bundled model (the synthetic one while
``models/default.npz`` is not there yet).  Set MACHINEDANCING_UPDATE_DOCS=1 to also copy the
demo's contact sheet to docs/images/demo_sheet.png (the README picture).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bpy

from media import bounding_box, mp4_tracks, silhouette
from songs import write_song

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / "blender_scripts"
sys.path.insert(0, str(SCRIPTS))
sys.path.insert(0, str(ROOT / "tests" / "core"))

import md_common  # noqa: E402

TINY = ["--resolution", "96x72", "--fps", "5", "--sheet-count", "4", "--sheet-columns", "2"]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    import choreography

    path = tmp_path_factory.mktemp("model") / "synthetic.npz"
    choreography.trained()[0].save(path)
    return path


@pytest.fixture(scope="module")
def song_dir(tmp_path_factory):
    """Two short synthesised songs with their true beats files."""
    from machinedancing.core.music import beats

    d = tmp_path_factory.mktemp("songs")
    for name, bpm in (("alpha", 128.0), ("beta", 140.0)):
        grid = write_song(d / f"{name}.wav", bpm=bpm, bars=4, seed=int(bpm))
        beats.write_beats_file(d / f"{name}.beats.txt", grid)
    return d


def run_script(name, *args, cwd=None, timeout=900):
    env = dict(os.environ, NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba")))
    return subprocess.run([sys.executable, str(SCRIPTS / name), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, env=env, timeout=timeout)


def error_lines(proc) -> list[str]:
    return [ln for ln in proc.stderr.splitlines() if ": error:" in ln]


def visible(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir()) if directory.exists() else []


# --------------------------------------------------------------------------- arguments

@pytest.mark.parametrize("argv,expected", [
    (["/opt/blender/blender", "-b", "--python", "SCRIPT", "--", "song.wav", "-o", "out"], ["song.wav", "-o", "out"]),
    (["/opt/blender/blender", "-b", "--python", "SCRIPT"], []),
    (["/opt/blender/blender", "-b", "x.blend", "--python", "SCRIPT", "--", "--", "a"], ["--", "a"]),
    (["SCRIPT", "song.wav", "--seed", "3"], ["song.wav", "--seed", "3"]),
    (["SCRIPT", "--", "song.wav"], ["song.wav"]),
    (["SCRIPT", "-o", "out", "--", "-odd.wav"], ["-o", "out", "--", "-odd.wav"]),
])
def test_script_arguments_under_blender_and_python(argv, expected, tmp_path):
    script = tmp_path / "generate.py"
    script.write_text("")
    argv = [str(script) if a == "SCRIPT" else a for a in argv]
    assert md_common.script_argv(argv, script=str(script)) == expected


def test_every_script_answers_help():
    for name in ("generate.py", "render_preview.py", "batch.py", "demo.py"):
        proc = run_script(name, "--help")
        assert proc.returncode == 0, (name, proc.stderr[-2000:])
        assert f"usage: {name}" in proc.stdout


# --------------------------------------------------------------------------- generate.py

def test_generate_writes_blend_and_vmd(song_dir, model_file, tmp_path, scene):
    out = tmp_path / "out"
    proc = run_script("generate.py", song_dir / "alpha.wav", "-o", out, "--model", model_file)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert visible(out) == ["alpha.blend", "alpha.vmd"]
    assert "beats from" in proc.stdout          # the beats file beside the song was used

    from machinedancing.core.music import beats
    from machinedancing.core.motion import vmd_file
    from machinedancing.core.motion.skeleton import POSE_BONES

    grid = beats.read_beats_file(song_dir / "alpha.beats.txt")
    motion = vmd_file.read_vmd(out / "alpha.vmd")
    tracks = motion.bone_tracks()
    assert set(POSE_BONES) <= set(tracks)
    first_beat_vmd = round(grid.times[0] * 30.0)
    last_beat_vmd = round(grid.times[-1] * 30.0)
    for name in POSE_BONES:
        frames = tracks[name].frames
        assert frames.min() <= first_beat_vmd + 1 and frames.max() >= last_beat_vmd - 1, name
    rot = tracks["左腕"].rotations
    assert np.ptp(rot, axis=0).max() > 0.05      # the arm actually moves

    bpy.ops.wm.open_mainfile(filepath=str(out / "alpha.blend"))
    arm = bpy.context.scene.machinedancing.target
    assert arm is not None and arm.type == "ARMATURE" and arm.animation_data.action is not None
    assert [m.name for m in bpy.context.scene.timeline_markers if m.name.startswith("Bar")]
    lo, hi = arm.animation_data.action.frame_range
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (int(lo), int(hi))


@pytest.mark.parametrize("case", ["missing", "not audio", "empty", "too few beats", "missing beats file"])
def test_generate_bad_input_one_line_exit_2_nothing_written(case, song_dir, model_file, tmp_path):
    out = tmp_path / "out"
    args = []
    if case == "missing":
        song = tmp_path / "no_such_song.wav"
        words = ["no_such_song.wav", "no such"]
    elif case == "not audio":
        song = tmp_path / "notes.wav"
        song.write_text("these are not the samples you are looking for\n" * 50)
        words = ["notes.wav"]
    elif case == "empty":
        song = tmp_path / "empty.wav"
        song.write_bytes(b"")
        words = ["empty.wav", "empty"]
    elif case == "too few beats":
        song = tmp_path / "few.wav"
        shutil.copy(song_dir / "alpha.wav", song)
        lines = (song_dir / "alpha.beats.txt").read_text().splitlines()
        data = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
        (tmp_path / "few.beats.txt").write_text("\n".join(data[:3]) + "\n")   # under one bar
        words = ["bar"]
    else:
        song = song_dir / "alpha.wav"
        args = ["--beats", tmp_path / "nothing.beats.txt"]
        words = ["nothing.beats.txt"]
    proc = run_script("generate.py", song, "-o", out, "--model", model_file, *args)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    lines = error_lines(proc)
    assert len(lines) == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]
    assert visible(out) == [], "a failed run left files behind"


# --------------------------------------------------------------------------- batch.py

def test_batch_skips_bad_songs_and_goes_on(song_dir, model_file, tmp_path):
    songs = tmp_path / "songs"
    songs.mkdir()
    for name in ("alpha", "beta"):
        shutil.copy(song_dir / f"{name}.wav", songs)
        shutil.copy(song_dir / f"{name}.beats.txt", songs)
    (songs / "broken.mp3").write_bytes(b"\x00\x01not an mp3" * 100)
    (songs / "readme.txt").write_text("not a song")
    out = tmp_path / "out"
    proc = run_script("batch.py", songs, "-o", out, "--model", model_file, *TINY)
    assert proc.returncode == 1, proc.stderr[-3000:]          # one song failed
    failures = [ln for ln in proc.stderr.splitlines() if "FAILED" in ln]
    assert len(failures) == 1 and "broken.mp3" in failures[0]
    assert "2 of 3 songs done" in proc.stdout
    expected = sorted(f"{n}{s}" for n in ("alpha", "beta") for s in (".blend", ".vmd", ".mp4", "_sheet.png"))
    assert visible(out) == expected
    for name in ("alpha", "beta"):
        assert "vide" in dict(mp4_tracks(out / f"{name}.mp4"))


def test_batch_of_a_folder_without_songs_exits_2(tmp_path):
    (tmp_path / "songs").mkdir()
    proc = run_script("batch.py", tmp_path / "songs", "-o", tmp_path / "out")
    assert proc.returncode == 2 and len(error_lines(proc)) == 1 and "no songs" in error_lines(proc)[0]


# --------------------------------------------------------------------------- demo.py

BUNDLED_MODEL = ROOT / "addon" / "machinedancing" / "models" / "default.npz"


def test_demo_on_the_synthesised_song(model_file, tmp_path, scene):
    out = tmp_path / "demo"
    model = [] if BUNDLED_MODEL.is_file() else ["--model", model_file]
    proc = run_script("demo.py", "-o", out, *model, "--bars", "4", "--resolution", "320x240", "--fps", "4",
                      "--sheet-count", "8")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert visible(out) == ["demo.blend", "demo.mp4", "demo.vmd", "demo_sheet.png",
                            "demo_song.beats.txt", "demo_song.wav"]
    from machinedancing.blender import preview_media

    tracks = dict(mp4_tracks(out / "demo.mp4"))
    assert tracks["vide"] > 5.0                                  # 4 bars at 120 BPM: 8 s of dance
    assert ("soun" in tracks) == preview_media.audio_supported()
    sheet = preview_media.read_png(out / "demo_sheet.png")
    assert sheet.shape[:2] == (2 * 120 + 3 * 4, 4 * 160 + 5 * 4)
    for k in range(8):
        r, c = divmod(k, 4)
        tile = sheet[4 + r * 124:4 + r * 124 + 120, 4 + c * 164:4 + c * 164 + 160]
        top, bottom, left, right = bounding_box(silhouette(tile))
        assert top > 0 and left > 0 and bottom < 119 and right < 159, (k, (top, bottom, left, right))
    if os.environ.get("MACHINEDANCING_UPDATE_DOCS"):
        docs = ROOT / "docs" / "images"
        docs.mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "demo_sheet.png", docs / "demo_sheet.png")
    # The saved .blend plays the song from where it now lives, not from the staging folder.
    bpy.ops.wm.open_mainfile(filepath=str(out / "demo.blend"))
    settings = bpy.context.scene.machinedancing
    paths = [Path(bpy.path.abspath(s.filepath)) for s in bpy.data.sounds] + (
        [Path(settings.audio_file)] if settings.audio_file else [])
    assert paths and all(p == (out / "demo_song.wav").resolve() for p in paths)


def test_demo_with_a_missing_audio_file(tmp_path):
    proc = run_script("demo.py", tmp_path / "gone.mp3", "-o", tmp_path / "demo")
    assert proc.returncode == 2 and len(error_lines(proc)) == 1 and "gone.mp3" in error_lines(proc)[0]
    assert visible(tmp_path / "demo") == []
