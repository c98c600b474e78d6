# SPDX-License-Identifier: GPL-3.0-or-later
"""The main job on a default input: a song -> out/demo/ with the .blend, the .vmd, a preview MP4
and a contact sheet.

    python build.py demo [AUDIO]                         (runs this with the project's venv)
    python blender_scripts/demo.py [AUDIO] [-o out/demo] [options]
    blender -b --python blender_scripts/demo.py -- [AUDIO] [-o out/demo] [options]

Without AUDIO the song is one the project synthesises itself (core/music/synth.py:
8 bars at 120 BPM, four timbres, about 18 s) with its true beats, written as
demo_song.wav + demo_song.beats.txt beside the results.  With AUDIO, its
beats come from --beats, "<AUDIO stem>.beats.txt" beside it, or are detected.
Writes OUT/demo.blend, OUT/demo.vmd, OUT/demo.mp4 (Workbench, 320x240 at 10
fps, the song muxed in) and OUT/demo_sheet.png; --keep-frames also keeps the
PNG frames.  Exit codes: 0 written, 2 bad input, 1 a bug.
"""
from __future__ import annotations

import os
import sys
import time
import wave
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import md_common  # noqa: E402

SCRIPT = "demo.py"
STEM = "demo"


def build_parser():
    p = md_common.ArgumentParser(SCRIPT, description=__doc__.split("\n\n")[0])
    p.add_argument("audio", type=Path, nargs="?", default=None, help="a song (default: a synthesised one)")
    p.add_argument("--beats", type=Path, default=None, help="beats file for AUDIO (default: beside it, or detected)")
    p.add_argument("-o", "--output-dir", type=Path, default=md_common.ROOT / "out" / "demo",
                   help="where to write (default: out/demo/)")
    g = p.add_argument_group("the synthesised song (without AUDIO)")
    g.add_argument("--bpm", type=float, default=120.0, help="tempo (default 120)")
    g.add_argument("--bars", type=int, default=8, help="length in bars (default 8, at least 2)")
    g.add_argument("--song-seed", type=int, default=0, help="seed of the notes (default 0)")
    md_common.add_generation_arguments(p)
    md_common.add_preview_arguments(p, frames_default=False)
    return p


def write_wav(path: Path, y, sr: int) -> None:
    """16-bit mono WAV (the standard library's wave: no extra package needed)."""
    import numpy as np

    pcm = np.clip(np.round(np.asarray(y, dtype=np.float64) * 32767.0), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sr))
        w.writeframes(pcm.tobytes())


def synthesised_song(addon, directory: Path, *, bpm: float, bars: int, seed: int) -> tuple[Path, Path]:
    """Write the demo song and its true beats into ``directory``; return (wav, beats file)."""
    if not (40.0 <= bpm <= 240.0):
        raise md_common.ScriptError(f"--bpm {bpm}: give a tempo between 40 and 240")
    if not (2 <= bars <= 64):
        raise md_common.ScriptError(f"--bars {bars}: give 2 to 64 bars (the dance needs at least two)")
    synth = addon.module("core.music.synth")
    beats = addon.module("core.music.beats")
    sections = [i % len(synth.TIMBRES) for i in range(4)] if bars % 4 == 0 else [0]
    y, sr, grid = synth.synthesize_song(bpm=bpm, bars=bars, sections=sections, seed=seed)
    wav, beats_file = directory / f"{STEM}_song.wav", directory / f"{STEM}_song.beats.txt"
    write_wav(wav, y, sr)
    beats.write_beats_file(beats_file, grid, header=f"demo song: {bars} bars at {bpm:g} BPM (true beats)")
    return wav, beats_file


def main(argv):
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    if args.audio is not None:
        md_common.check_song(args.audio)
    addon = md_common.load_addon()
    settings = md_common.preview_settings(args, addon.module("blender.preview"))
    out = args.output_dir
    with md_common.staged_outputs(out) as stage:
        if args.audio is None:
            song, beats = synthesised_song(addon, stage, bpm=args.bpm, bars=args.bars, seed=args.song_seed)
            # The .blend's sound strip must point where the song will live, not into the stage.
            final_song = out.resolve() / song.name
        else:
            song = args.audio.resolve()
            beats = args.beats if args.beats is not None else md_common.beats_file_for(song)
            final_song = song
        t_song = time.perf_counter()
        scene, armature = md_common.build_dance_scene(addon, song, beats_file=beats, seed=args.seed,
                                                      variation=args.variation, model=args.model,
                                                      **md_common.generation_settings(args))
        t_dance = time.perf_counter()
        result = md_common.render_scene_preview(addon, scene, armature, stage, STEM, settings)
        t_render = time.perf_counter()
        if final_song != song:
            repoint_song(scene, song, final_song)
        md_common.write_blend_and_vmd(stage, STEM, armature, every_frame=args.every_frame)
    t_end = time.perf_counter()
    print(f"{SCRIPT}: wrote {out}/: {STEM}.blend, {STEM}.vmd"
          + (f", {STEM}.mp4 ({'with' if result.mp4_has_audio else 'without'} the song)" if result.mp4 else "")
          + (f", {STEM}_sheet.png" if result.contact_sheet else "")
          + (f", {STEM}_song.wav + beats" if args.audio is None else ""))
    print(f"{SCRIPT}: frames {scene.frame_start}-{scene.frame_end}; times: song {t_song - t0:.1f} s, "
          f"dance {t_dance - t_song:.1f} s, preview {t_render - t_dance:.1f} s "
          f"({len(result.scene_frames)} frames, {result.seconds_per_frame:.2f} s/frame), total {t_end - t0:.1f} s")
    return 0


def repoint_song(scene, old: Path, new: Path) -> None:
    """Point the scene's sound strips and the panel's audio file from ``old`` to ``new``."""
    import bpy

    for sound in bpy.data.sounds:
        if Path(bpy.path.abspath(sound.filepath)).resolve() == old.resolve():
            sound.filepath = str(new)
    settings = scene.machinedancing
    if settings.audio_file and Path(bpy.path.abspath(settings.audio_file)).resolve() == old.resolve():
        settings.audio_file = str(new)


if __name__ == "__main__":
    md_common.run(main, SCRIPT)
