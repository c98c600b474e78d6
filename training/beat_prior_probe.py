# SPDX-License-Identifier: GPL-3.0-or-later
"""Direction 1 probe: a per-vocabulary beat score added to the Viterbi emission (no warp).

    PYTHONPATH=addon python training/beat_prior_probe.py weight ...
"""
import sys
from pathlib import Path

import numpy as np

from machinedancing.core.music import audio, beats
from machinedancing.core.model import hmm
from machinedancing.core.evaluation import metrics, song_checks
from machinedancing.core import pipeline

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
weights = [float(a) for a in sys.argv[1:]] or [0.0, 1.0, 3.0, 10.0]
cases = song_checks.song_cases(SHARED / "music")
cases.append(song_checks.SongCase("wavefile_short", SHARED / "mmd" / "wavefile_short.mp3",
                                  Path(__file__).resolve().parent / "wavefile_short.beats.txt"))
model = pipeline.resolve_model(None)
# score of each vocabulary: log (FACT + Bailando at its beats / at half-beats) of its mean window
# played at 170 BPM (a bar = 1.41 s) at 30 fps
bar_s, fps = 4 * 60 / 170.0, 30.0
t = np.arange(-0.5, 1.0, 1.0 / (bar_s * fps))
beat_t = (np.arange(-2, 4) / 4.0) * bar_s
score = np.zeros(model.n_vocab)
for v in range(model.n_vocab):
    body = metrics.pose_body_joints(model.window_poses(v, t))
    at = metrics.beat_alignment(body, fps, beat_t, start_time=t[0] * bar_s)
    off = metrics.beat_alignment(body, fps, beat_t + bar_s / 8, start_time=t[0] * bar_s)
    score[v] = np.log((at.fact + at.bailando + 0.05) / (off.fact + off.bailando + 0.05))
gen = model.generated_vocabularies
print(f"vocabulary beat scores (generated): median {np.median(score[gen]):.2f}, "
      f"share > 0: {np.mean(score[gen] > 0):.2f}, max {score[gen].max():.2f}")
orig = hmm.music_emission
print("song weight beat_ratio speed_x distinct")
for case in cases:
    y, sr = audio.load_audio(case.audio)
    dur = len(y) / sr
    feats = audio.compute_features(y, sr, mel_power=audio.mel_power_spectrogram(y, sr))
    grid = beats.read_beats_file(case.beats)
    for w in weights:
        hmm.music_emission = lambda *a, w=w: orig(*a) + w * score[None, :]
        d = model.generate(feats, grid, dur, beat_accent=0.0)
        hmm.music_emission = orig
        body = metrics.pose_body_joints(np.asarray(d.pose, float))
        at = metrics.beat_alignment(body, d.fps, grid.times)
        off = metrics.beat_alignment(body, d.fps, song_checks.half_beat_shifted(grid.times))
        ratio = (at.fact + at.bailando) / max(off.fact + off.bailando, 1e-9)
        print(f"{case.name} {w:g} {ratio:.2f} {song_checks.dance_speed(d.pose, d.fps) / 5.91:.2f} "
              f"{len(set(d.vocab.tolist()))}", flush=True)
