# SPDX-License-Identifier: GPL-3.0-or-later
"""A song (+ its beats) -> a .blend with the standard armature dancing, and the dance as a .vmd.

    blender -b --python blender_scripts/generate.py -- SONG [--beats BEATS] [-o OUT_DIR] [options]
    python blender_scripts/generate.py SONG [--beats BEATS] [-o OUT_DIR] [options]

Writes OUT_DIR/NAME.blend and OUT_DIR/NAME.vmd (NAME: the song's stem, or
--name), both or neither.  Uses the add-on's operators as a user would:
create the standard armature, load the song as a sound strip at frame 1,
write the beats as timeline markers (from --beats, a "<song>.beats.txt"
beside the song, or detected), generate the dance, export the VMD, save.
Exit codes: 0 written, 2 bad input (one line on stderr), 1 a bug.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import md_common  # noqa: E402

SCRIPT = "generate.py"


def build_parser():
    p = md_common.ArgumentParser(SCRIPT, description=__doc__.split("\n\n")[0])
    p.add_argument("song", type=Path, help="the song (wav, flac, ogg, mp3)")
    p.add_argument("--beats", type=Path, default=None,
                   help="beats file (one beat time per line; bar starts marked); default: SONG's "
                        "<stem>.beats.txt when it exists, else detected")
    p.add_argument("--detect-beats", action="store_true", help="detect beats even if a beats file sits beside SONG")
    p.add_argument("-o", "--output-dir", type=Path, default=Path("out"), help="where to write (default: out/)")
    p.add_argument("--name", default=None, help="output file stem (default: the song's stem)")
    md_common.add_generation_arguments(p)
    return p


def main(argv):
    args = build_parser().parse_args(argv)
    song = md_common.check_song(args.song)
    beats = args.beats
    if beats is None and not args.detect_beats:
        beats = md_common.beats_file_for(song)
    t0 = time.perf_counter()
    addon = md_common.load_addon()
    scene, armature = md_common.build_dance_scene(addon, song, beats_file=beats, seed=args.seed,
                                                  variation=args.variation, model=args.model,
                                                  **md_common.generation_settings(args))
    stem = args.name or song.stem
    with md_common.staged_outputs(args.output_dir) as stage:
        md_common.write_blend_and_vmd(stage, stem, armature, every_frame=args.every_frame)
    out = args.output_dir
    print(f"{SCRIPT}: wrote {out / (stem + '.blend')} and {out / (stem + '.vmd')} "
          f"(frames {scene.frame_start}-{scene.frame_end}, beats {'from ' + str(beats) if beats else 'detected'}, "
          f"{time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    md_common.run(main, SCRIPT)
