# SPDX-License-Identifier: GPL-3.0-or-later
"""Sweep of the beat accent α on the real songs: beat ratio, speed ×, jerk ratio per song.

    PYTHONPATH=addon python training/beat_accent_songs.py [alpha ...]
"""
import sys
from pathlib import Path

import numpy as np

from machinedancing.core import audio, beats, metrics, pipeline, song_checks
from machinedancing.core.beat_accent import accented_positions

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
alphas = [float(a) for a in sys.argv[1:]] or [0.0, 0.25, 0.5, 0.75, 0.9, 1.0]
cases = song_checks.song_cases(SHARED / "music")
cases.append(song_checks.SongCase("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3",
                                  Path(__file__).resolve().parent / "wavefile_short.beats.txt"))
model = pipeline.resolve_model(None)
REF = 5.91  # training dances' mean upper-body speed (u/s), report
print("song alpha beat_ratio fact bail fact_off bail_off speed_x jerk_ratio")
for case in cases:
    y, sr = audio.load_audio(case.audio)
    dur = len(y) / sr
    feats = audio.compute_features(y, sr, mel_power=audio.mel_power_spectrogram(y, sr))
    grid = beats.read_beats_file(case.beats)
    for a in alphas:
        d = model.generate(feats, grid, dur, beat_accent=a)
        pose = np.asarray(d.pose, float)
        body = metrics.pose_body_joints(pose)
        at = metrics.beat_alignment(body, d.fps, grid.times)
        off = metrics.beat_alignment(body, d.fps, song_checks.half_beat_shifted(grid.times))
        ratio = (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9)
        jj = metrics.join_jerk(body, d.fps, grid.time_to_position(d.times))
        sp = song_checks.dance_speed(pose, d.fps) / REF
        print(f"{case.name} {a:.2f} {ratio:.2f} {at.fact:.3f} {at.bailando:.3f} {off.fact:.3f} {off.bailando:.3f} "
              f"{sp:.2f} {jj.ratio:.2f}", flush=True)
