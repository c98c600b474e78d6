# SPDX-License-Identifier: GPL-3.0-or-later
"""Key reduction: the time for a 3-minute dance, and the keys it gives on real dances.

``bench_reduce_three_minutes``: ``dance_keys.reduce_pose`` on a 3-minute dance (5400
frames x 20 bones at 30 fps, beats preferred): the bundled model's dance for the 3-minute
``chaos_god.ogg`` (../shared/data/music) when present, else a synthetic dance of hand-made-
like moves.  Best of three, wall and CPU time.

``bench_reduced_dances``: keys per bone per second, VMD size against the every-frame file,
worst errors and the share of keys on beats, for the bundled model's dances of
wavefile_short.mp3 and the four songs of ../shared/data/music (their beats files), and for
the six hand-made dances of ../shared/data/mmd baked at 30 fps (their authors' keys per bone
per second alongside: the legs' come from IK there).  Keys per bone per *beat* too (the
songs' beats files; the hand-made dances' tempi from training/manifest.toml): a dance at
a faster tempo makes the same moves in less time and needs more keys per second for them.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from benchmarks.common import ROOT, shared_data_dir

SONGS = ("armygeddon", "chaos_god", "internal_degeneration", "mutilated_mime")
THREE_MINUTES = 5400


def _bundled_dance(song: Path, beats: Path):
    from machinedancing.core import pipeline

    os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba"))
    return pipeline.generate_dance(song, beats=beats)


def _synthetic_pose(T: int, seed: int = 0) -> np.ndarray:
    """(T, 79) moves held, eased and reversed on a 120 BPM beat, as hand-made dances do."""
    from machinedancing.core.motion import quat

    rng = np.random.default_rng(seed)
    beat = 15                                        # frames per beat at 120 BPM
    keys = np.arange(0, T + beat, beat)
    pose = np.zeros((T, 79))
    t = np.arange(T)
    k = np.minimum(t // beat, keys.shape[0] - 2)
    u = (t - keys[k]) / beat
    ease = u * u * (3 - 2 * u)
    pose[:, :3] = np.cumsum(rng.normal(scale=0.3, size=(keys.shape[0], 3)), axis=0)[k] * (1 - ease)[:, None] \
        + np.cumsum(rng.normal(scale=0.3, size=(keys.shape[0], 3)), axis=0)[k + 1] * ease[:, None]
    for b in range(19):
        targets = quat.from_axis_angle(rng.normal(size=(keys.shape[0], 3)), rng.uniform(-0.8, 0.8, keys.shape[0]))
        pose[:, 3 + 4 * b:7 + 4 * b] = quat.slerp(targets[k], targets[k + 1], ease)
    return pose


def bench_reduce_three_minutes() -> dict[str, float]:
    from machinedancing.core.motion import dance_keys

    data = shared_data_dir()
    song = data / "music" / "chaos_god.ogg" if data is not None else None
    if song is not None and song.is_file():
        dance = _bundled_dance(song, song.with_name("chaos_god.beats.txt"))
        pose, grid, what = np.asarray(dance.pose, dtype=float)[:THREE_MINUTES], dance.grid, "bundled model, chaos_god"
    else:
        print("    ../shared/data/music is absent: a synthetic 3-minute dance instead of the bundled model's")
        from machinedancing.core.music.beats import BeatGrid

        pose = _synthetic_pose(THREE_MINUTES)
        grid, what = BeatGrid.from_bpm(120.0, 0.0, THREE_MINUTES / 30.0), "synthetic"
    wall = cpu = float("inf")
    for _ in range(3):
        w0, c0 = time.perf_counter(), time.process_time()
        reduced = dance_keys.reduce_pose(pose, fps=30.0, grid=grid)
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    print(f"    ({what}: {pose.shape[0]} frames x 20 bones)")
    return {"reduce a 3-minute dance (5400 frames x 20 bones), wall (s)": wall,
            "  CPU (s)": cpu,
            "  keys per bone per second": reduced.keys_per_bone_per_second(),
            "  worst rotation error (deg)": reduced.max_rotation_error_deg,
            "  worst centre error (MMD units)": reduced.max_position_error}


def _vmd_bytes(tracks) -> int:
    from machinedancing.core.motion import vmd, vmd_file

    return len(vmd_file.serialize_vmd(vmd.VmdMotion.from_bone_tracks(tracks)))


def _manifest_tempi() -> dict[str, float]:
    """Beats per minute of each training dance of training/manifest.toml, by VMD file stem."""
    from machinedancing.core.manifest import read_manifest
    from machinedancing.core.music.beats import read_beats_file

    tempi = {}
    for spec in read_manifest(ROOT / "training" / "manifest.toml").dances:
        if spec.vmd is None:
            continue
        if spec.bpm is not None:
            tempi[spec.vmd.stem] = float(spec.bpm)
        elif spec.beats_file is not None:
            tempi[spec.vmd.stem] = read_beats_file(spec.beats_file).tempo_bpm()
    return tempi


def _figures(name: str, pose: np.ndarray, grid, figures: dict, authored: float | None = None,
             bpm: float | None = None) -> None:
    from machinedancing.core.motion import dance_keys

    t0 = time.perf_counter()
    reduced = dance_keys.reduce_pose(pose, fps=30.0, grid=grid)
    seconds = time.perf_counter() - t0
    size = _vmd_bytes(dance_keys.reduced_bone_tracks(reduced, pose))
    dense = _vmd_bytes(dance_keys.every_frame_bone_tracks(pose))
    figures[f"{name}: keys per bone per second"] = reduced.keys_per_bone_per_second()
    if bpm is None and grid is not None:
        bpm = grid.tempo_bpm()
    if bpm is not None:
        figures[f"{name}:   keys per bone per beat (at {bpm:.0f} BPM)"] = reduced.keys_per_bone_per_second() * 60.0 / bpm
    if authored is not None:
        figures[f"{name}:   its author's keys per bone per second (pose bones)"] = authored
    figures[f"{name}:   VMD size / every-frame VMD"] = size / dense
    figures[f"{name}:   worst rotation error (deg)"] = reduced.max_rotation_error_deg
    figures[f"{name}:   worst centre error (units)"] = reduced.max_position_error
    if grid is not None:
        figures[f"{name}:   keys on beats or half-beats (share)"] = reduced.preferred_fraction
    figures[f"{name}:   reduction time (s)"] = seconds


def bench_reduced_dances() -> dict[str, float]:
    from machinedancing.core.motion import bake, vmd_file
    from machinedancing.core.motion.skeleton import POSE_BONES

    data = shared_data_dir()
    if data is None:
        print("    skipped: ../shared/data is absent (set MACHINEDANCING_SHARED_DATA)")
        return {}
    figures: dict[str, float] = {}
    songs = [(data / "mmd" / "wavefile_short.mp3", ROOT / "training" / "wavefile_short.beats.txt")]
    songs += [(data / "music" / f"{s}.ogg", data / "music" / f"{s}.beats.txt") for s in SONGS]
    for song, beats in songs:
        if song.is_file():
            dance = _bundled_dance(song, beats)
            _figures(f"bundled model, {song.stem}", np.asarray(dance.pose, dtype=float), dance.grid, figures)
    tempi = _manifest_tempi()
    for path in sorted((data / "mmd").glob("*.vmd")):
        motion = vmd_file.read_vmd(path)
        pose = np.asarray(bake.bake_motion(motion, fps=30.0).pose, dtype=float)
        counts = motion.bone_key_counts()
        authored = np.mean([counts.get(b, 0) for b in POSE_BONES]) / (pose.shape[0] / 30.0)
        _figures(f"hand-made {path.stem} (baked)", pose, None, figures, authored, tempi.get(path.stem))
    return figures
