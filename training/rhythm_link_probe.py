# SPDX-License-Identifier: GPL-3.0-or-later
"""Is there a rhythm link to build on?  Whether the real WAVEFILE dance's stillness within each bar follows
its music's accents (issue 20's "rhythm" direction, measured before it was built; it was not).

    PYTHONPATH=$PWD/addon:$PWD .venv/bin/python training/rhythm_link_probe.py

Per bar (the dance baked at 30 fps on its song, ../shared/data/mmd), the dance's stillness per eighth (minus
its joints' mean speed over the 4 samples around each eighth) against the music's accents per eighth
(`bar_features.BarMusic.accents`), both centred and normalised in the bar: their mean correlation over the
bars, and the same with the bars shuffled (200 draws).  A second view compares each bar's deviation from
the song's usual pattern.  2026-12-25: 0.034 against 0.057 ± 0.054 shuffled; -0.008 against 0.000 ± 0.054.
"""

from pathlib import Path

import numpy as np

from machinedancing.core.evaluation import folds, structure_checks, structure_measures as sm
from machinedancing.core.music import audio, bar_features

HERE = Path(__file__).resolve().parent
SONG = HERE.parent.parent / "shared" / "data" / "mmd" / "wavefile_short.mp3"


def unit_rows(x: np.ndarray) -> np.ndarray:
    """``x (N, 8)`` centred and normalised row by row."""
    x = x - x.mean(axis=1, keepdims=True)
    return x / (np.linalg.norm(x, axis=1, keepdims=True) + 1e-9)


def stillness_per_eighth(windows: np.ndarray) -> np.ndarray:
    """(N, 8) minus the joints' mean speed around each eighth of bars of joints ``windows (N, 32, J, 3)``."""
    speed = np.linalg.norm(np.diff(windows, axis=1), axis=-1).mean(axis=-1)          # (N, 31)
    speed = np.concatenate([speed, speed[:, -1:]], axis=1)
    eighth = (np.arange(32) + 2) // 4 % 8                                            # samples 4k-2 .. 4k+1
    return -np.stack([speed[:, eighth == k].mean(axis=1) for k in range(8)], axis=1)


def mean_match(a: np.ndarray, b: np.ndarray, rng, draws: int = 200) -> tuple[float, float, float]:
    """Mean row correlation of ``a`` and ``b`` (N, 8), and its mean and spread with ``a``'s rows shuffled."""
    real = float(np.mean(np.sum(a * b, axis=1)))
    shuffled = [np.mean(np.sum(a[rng.permutation(len(a))] * b, axis=1)) for _ in range(draws)]
    return real, float(np.mean(shuffled)), float(np.std(shuffled))


def main():
    dance = next(d for d in folds.load_dances(HERE / "manifest.toml") if d.has_music)
    y, sr = audio.load_audio(SONG)
    mel, chroma = audio.mel_and_chroma(y, sr)
    duration = len(y) / sr
    bars = sm.whole_bars(dance.grid, 0.0, duration)
    music = bar_features.bar_music(mel, chroma, dance.grid, bars)
    joints = structure_checks.real_dance_joints(dance, duration)
    t = sm.bar_sample_times(dance.grid, bars)
    windows = joints.at(t.reshape(-1)).reshape(t.shape + (-1, 3))
    inside = music.inside
    still, accents = stillness_per_eighth(windows)[inside], music.accents[inside]
    rng = np.random.default_rng(0)
    print("stillness vs accents, per bar: real %.3f, bars shuffled %.3f ± %.3f" %
          mean_match(unit_rows(still), unit_rows(accents), rng))
    print("each bar's deviation from the song's pattern: real %.3f, bars shuffled %.3f ± %.3f" %
          mean_match(unit_rows(still - still.mean(axis=0)), unit_rows(accents - accents.mean(axis=0)), rng))


if __name__ == "__main__":
    main()
