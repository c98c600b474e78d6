# SPDX-License-Identifier: GPL-3.0-or-later
"""Contact sheets for the evaluation report: a generated dance beside a real one, on each song.

    python blender_scripts/report_sheets.py SONG_DIR [-o out/report/sheets] [--model M]
                                            [--manifest training/manifest.toml] [--bars 2]
    blender -b --python blender_scripts/report_sheets.py -- SONG_DIR [...]

For every song in SONG_DIR with a NAME.beats.txt beside it: the dance the model
generates on the song's beats, and the training dance of the manifest whose tempo
is nearest the song's, each rendered (Workbench, 320x240) on every beat of two
bars from the middle of the dance; one PNG per song, OUT/NAME.png, the generated
dance on the top row and the real one below.  ``python build.py report`` runs it
before the report, which links the sheets.  Exit codes: 0 written, 2 bad input, 1 a bug.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import md_common  # noqa: E402

SCRIPT = "report_sheets.py"


def build_parser():
    p = md_common.ArgumentParser(SCRIPT, description=__doc__.split("\n\n")[0])
    p.add_argument("songs", type=Path, help="a folder of songs with NAME.beats.txt beside them")
    p.add_argument("-o", "--output-dir", type=Path, default=md_common.ROOT / "out" / "report" / "sheets",
                   help="where the sheets go (default: out/report/sheets/)")
    p.add_argument("--model", type=Path, default=None, help="model file (default: the bundled one)")
    p.add_argument("--manifest", type=Path, default=md_common.ROOT / "training" / "manifest.toml",
                   help="the training manifest whose dances are shown beside (default: training/manifest.toml)")
    p.add_argument("--bars", type=int, default=2, help="bars shown, one frame per beat (default 2)")
    return p


def beat_frames(grid, bars: int, first_scene_frame: float) -> list[int]:
    """Scene frames of the beats of ``bars`` bars from the middle of ``grid`` (time 0 on
    ``first_scene_frame``)."""
    import numpy as np

    starts = np.flatnonzero(grid.is_bar_start())
    middle = starts[max(0, len(starts) // 2 - bars // 2)]
    idx = np.arange(middle, min(middle + 4 * bars, len(grid.times)))
    return [int(round(first_scene_frame + 30.0 * t)) for t in grid.times[idx]]


def nearest_dance(manifest, tempo: float):
    """(spec, grid in the dance's own seconds) of the manifest dance whose tempo is nearest ``tempo``."""
    from machinedancing.core.music import beats as beats_mod
    from machinedancing.core.motion import vmd_file

    best = None
    for spec in manifest.dances:
        if spec.vmd is None:
            continue
        if spec.bpm is not None:
            last_frame = float(vmd_file.read_vmd(spec.vmd).bones["frame"].max())
            grid = beats_mod.BeatGrid.from_bpm(spec.bpm, spec.downbeat_frame / 30.0, last_frame / 30.0)
        elif spec.beats_file is not None:
            grid = beats_mod.read_beats_file(spec.beats_file).shifted(spec.audio_offset_frames / 30.0)
        else:
            continue
        score = abs(grid.tempo_bpm() - tempo)
        if best is None or score < best[0]:
            best = (score, spec, grid)
    return (best[1], best[2]) if best else (None, None)


def render_beats(addon, scene, armature, frames: list[int], work: Path) -> list[Path]:
    """Render ``frames`` of ``armature``'s dance (camera framed on those frames) into ``work``."""
    import numpy as np

    preview = addon.module("blender.preview")
    framing = addon.module("blender.preview_framing")
    settings = preview.PreviewSettings()
    meshes = framing.ensure_stick_figure(armature, scene)
    flat = framing.animated_points(scene, meshes, frames).reshape(-1, 3)
    framing.frame_camera(scene, flat, settings.resolution, margin=settings.margin, yaw_degrees=settings.yaw_degrees,
                         elevation_degrees=settings.elevation_degrees, lens_mm=settings.lens_mm)
    extent = float(np.max(flat.max(axis=0) - flat.min(axis=0)))
    preview.setup_workbench(scene, settings, meshes, floor_height=float(flat[:, 2].min()), floor_size=extent * 400.0,
                            floor_centre=(float(flat[:, 0].mean()), float(flat[:, 1].mean())))
    # beats are not evenly stepped frames: one render per beat
    return [preview.render_frames(scene, [f], work / f"beat_{i:02d}")[0] for i, f in enumerate(frames)]


def main(argv):
    args = build_parser().parse_args(argv)
    if not args.songs.is_dir():
        raise md_common.ScriptError(f"{args.songs}: no such folder; give a folder of songs with NAME.beats.txt beside them")
    if args.bars < 1:
        raise md_common.ScriptError(f"--bars {args.bars}: give at least 1")
    addon = md_common.load_addon()
    manifest = addon.module("core.manifest").read_manifest(args.manifest)
    beats_mod = addon.module("core.music.beats")
    preview_media = addon.module("blender.preview_media")
    vmd_import = addon.module("blender.vmd_import")
    cases = addon.module("core.evaluation.song_checks").song_cases(args.songs)
    if not cases:
        raise md_common.ScriptError(f"{args.songs}: no song with a NAME.beats.txt beside it")
    args.output_dir.mkdir(parents=True, exist_ok=True)
    for case in cases:
        grid = beats_mod.read_beats_file(case.beats)
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            scene, armature = md_common.build_dance_scene(addon, case.audio, beats_file=case.beats, model=args.model)
            generated = render_beats(addon, scene, armature, beat_frames(grid, args.bars, 1.0), work / "generated")
            spec, real_grid = nearest_dance(manifest, grid.tempo_bpm())
            real = []
            if spec is not None:
                scene = md_common.new_scene()
                md_common.call_operator("machinedancing.create_armature")
                armature = scene.machinedancing.target
                vmd_import.import_vmd(spec.vmd, armature)
                # VMD frame f plays on scene frame f + 1
                real = render_beats(addon, scene, armature, beat_frames(real_grid, args.bars, 1.0), work / "real")
            sheet = args.output_dir / f"{case.name}.png"
            paths = generated + real
            preview_media.write_contact_sheet(paths, sheet, count=len(paths), columns=len(generated), scale=0.5)
        print(f"{SCRIPT}: {sheet}: generated ({grid.tempo_bpm():.0f} BPM)"
              + (f" beside {spec.name} ({real_grid.tempo_bpm():.0f} BPM)" if spec is not None else ""))
    return 0


if __name__ == "__main__":
    md_common.run(main, SCRIPT)
