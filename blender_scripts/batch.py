# SPDX-License-Identifier: GPL-3.0-or-later
"""A folder of songs -> a .blend, a .vmd and a preview .mp4 for each song.

    blender -b --python blender_scripts/batch.py -- SONGS_DIR [-o OUT_DIR] [options]
    python blender_scripts/batch.py SONGS_DIR [-o OUT_DIR] [options]

Every audio file in SONGS_DIR (wav, flac, ogg, mp3, ...; --recursive for
sub-folders) gets OUT_DIR/NAME.blend, NAME.vmd, NAME.mp4 and NAME_sheet.png
(--keep-frames: also NAME_frames/).  A song's beats come from
"NAME.beats.txt" beside it (or in --beats-dir) when there is one, else they
are detected.  A song that fails (unreadable, too short, too few beats...)
is reported and skipped, with nothing of it written; the batch goes on.
Exit codes: 0 every song done, 1 some songs failed, 2 bad arguments / no songs.
"""
from __future__ import annotations

import os
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import md_common  # noqa: E402

SCRIPT = "batch.py"


def build_parser():
    p = md_common.ArgumentParser(SCRIPT, description=__doc__.split("\n\n")[0])
    p.add_argument("songs_dir", type=Path, help="folder of songs")
    p.add_argument("-o", "--output-dir", type=Path, default=Path("out") / "batch",
                   help="where to write (default: out/batch/)")
    p.add_argument("--beats-dir", type=Path, default=None, help="folder of NAME.beats.txt files (default: SONGS_DIR)")
    p.add_argument("--recursive", action="store_true", help="also take songs from sub-folders")
    p.add_argument("--no-preview", action="store_true", help="only .blend and .vmd, no render")
    md_common.add_generation_arguments(p)
    md_common.add_preview_arguments(p, frames_default=False)
    return p


def find_songs(folder: Path, recursive: bool) -> list[Path]:
    pattern = "**/*" if recursive else "*"
    return sorted(p for p in folder.glob(pattern)
                  if p.is_file() and p.suffix.lower() in md_common.AUDIO_SUFFIXES and not p.name.startswith("."))


def main(argv):
    args = build_parser().parse_args(argv)
    if not args.songs_dir.is_dir():
        raise md_common.ScriptError(f"{args.songs_dir}: no such folder; give a folder of songs")
    songs = find_songs(args.songs_dir, args.recursive)
    if not songs:
        raise md_common.ScriptError(f"{args.songs_dir}: no songs in it ({', '.join(md_common.AUDIO_SUFFIXES)})")
    stems = [s.stem for s in songs]
    clashes = sorted({s for s in stems if stems.count(s) > 1})
    if clashes:
        raise md_common.ScriptError(f"{args.songs_dir}: several songs are named {', '.join(clashes)}; "
                                    "rename them so each gets its own outputs")
    addon = md_common.load_addon()
    settings = None if args.no_preview else md_common.preview_settings(args, addon.module("blender.preview"))
    done, failed = [], []
    t_all = time.perf_counter()
    for i, song in enumerate(songs, 1):
        t0 = time.perf_counter()
        print(f"{SCRIPT}: [{i}/{len(songs)}] {song.name}", flush=True)
        try:
            md_common.ensure_registered(addon)
            beats = md_common.beats_file_for(song, args.beats_dir)
            scene, armature = md_common.build_dance_scene(addon, song, beats_file=beats, seed=args.seed,
                                                          variation=args.variation, model=args.model,
                                                          **md_common.generation_settings(args))
            with md_common.staged_outputs(args.output_dir) as stage:
                if settings is not None:  # first, so the .blend keeps the preview camera and settings
                    md_common.render_scene_preview(addon, scene, armature, stage, song.stem, settings)
                md_common.write_blend_and_vmd(stage, song.stem, armature, every_frame=args.every_frame)
        except Exception as exc:  # noqa: BLE001 - one bad song must not stop the batch
            if md_common.is_user_error(exc) or isinstance(exc, OSError):
                message = str(exc)
            else:
                traceback.print_exc()
                message = f"{type(exc).__name__}: {exc} (a bug; please report it)"
            print(f"{SCRIPT}: FAILED {song.name}: {message}", file=sys.stderr, flush=True)
            failed.append((song, message))
            continue
        seconds = time.perf_counter() - t0
        done.append((song, seconds))
        print(f"{SCRIPT}: done {song.name} -> {args.output_dir / song.stem}.{{blend,vmd"
              f"{'' if settings is None else ',mp4'}}} ({seconds:.1f} s)", flush=True)
    print(f"{SCRIPT}: {len(done)} of {len(songs)} songs done in {time.perf_counter() - t_all:.1f} s"
          + (f"; failed: {', '.join(s.name for s, _ in failed)}" if failed else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    md_common.run(main, SCRIPT)
