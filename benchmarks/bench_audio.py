# SPDX-License-Identifier: GPL-3.0-or-later
"""Audio front end: load + features + beats, warm and cold (a fresh process, empty numba cache)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from benchmarks.common import ROOT, best_of, shared_data_dir

_COLD = r"""
import json, sys, time
t0 = time.perf_counter()
from machinedancing.core.music import audio, beats
y, sr = audio.load_audio(sys.argv[1])
t1 = time.perf_counter()
mel = audio.mel_power_spectrogram(y, sr)
feats = audio.compute_features(y, sr, mel_power=mel)
grid = beats.detect_beats(y, sr, mel_power=mel)
t2 = time.perf_counter()
print(json.dumps({"load": t1 - t0, "features_beats": t2 - t1, "total": t2 - t0}))
"""


def _analyse(path):
    from machinedancing.core.music import audio, beats

    y, sr = audio.load_audio(path)
    mel = audio.mel_power_spectrogram(y, sr)
    audio.compute_features(y, sr, mel_power=mel)
    return beats.detect_beats(y, sr, mel_power=mel)


def _cold(path) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT / "addon"))
        out = subprocess.run([sys.executable, "-c", _COLD, str(path)], env=env, capture_output=True,
                             text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _synth_file(folder, minutes=3.0):
    import numpy as np
    import soundfile

    from machinedancing.core.music import synth

    bpm = 132.0
    bars = int(minutes * 60 / (4 * 60 / bpm))
    y, sr, _ = synth.synthesize_song(bpm=bpm, bars=bars, sections=np.arange(bars) // 8 % 5, seed=0)
    path = os.path.join(folder, "synth3min.flac")
    soundfile.write(path, y, sr)
    return path, len(y) / sr


def bench_shared_song():
    data = shared_data_dir()
    if data is None:
        print("    ../shared/data is absent: skipped")
        return {}
    path = data / "mmd" / "wavefile_short.mp3"
    _analyse(path)
    from machinedancing.core.music import audio, beats

    y, sr = audio.load_audio(path)
    mel = audio.mel_power_spectrogram(y, sr)
    cold = _cold(path)
    return {
        "wavefile 90 s: load (s, warm)": best_of(lambda: audio.load_audio(path)),
        "wavefile 90 s: features (s, warm)": best_of(lambda: audio.compute_features(y, sr)),
        "wavefile 90 s: beats (s, warm)": best_of(lambda: beats.detect_beats(y, sr, mel_power=mel)),
        "wavefile 90 s: load+features+beats (s, warm)": best_of(lambda: _analyse(path)),
        "wavefile 90 s: load+features+beats incl. imports (s, cold process, empty numba cache)": cold["total"],
    }


def bench_real_3min_song():
    """Real 3-minute songs from ../shared/data/music (Muldjord, CC BY-SA 3.0): armygeddon.ogg (198 s), and
    mutilated_mime.ogg (194 s), whose second-pass path changes the bar phase, so it is decoded a third time."""
    data = shared_data_dir()
    if data is None or not (data / "music" / "armygeddon.ogg").is_file():
        print("    ../shared/data/music is absent: skipped")
        return {}
    from machinedancing.core.music import audio, beats

    figures = {}
    for name in ("armygeddon", "mutilated_mime"):
        path = data / "music" / f"{name}.ogg"
        _analyse(path)
        y, sr = audio.load_audio(path)
        mel = audio.mel_power_spectrogram(y, sr)
        seconds = len(y) / sr
        figures[f"{name} {seconds:.0f} s: beats + bars (s, warm)"] = best_of(
            lambda: beats.detect_beats(y, sr, mel_power=mel))
        figures[f"{name} {seconds:.0f} s: load+features+beats (s, warm)"] = best_of(lambda: _analyse(path))
    return figures


def bench_synthetic_3min():
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        path, seconds = _synth_file(folder)
        synth_time = time.perf_counter() - t0
        _analyse(path)
        warm = best_of(lambda: _analyse(path))
        cold = _cold(path)
    return {
        f"synthesised {seconds:.0f} s song: synthesis (s)": synth_time,
        f"synthesised {seconds:.0f} s song: load+features+beats (s, warm)": warm,
        f"synthesised {seconds:.0f} s song: load+features+beats incl. imports (s, cold process)": cold["total"],
    }
