# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthesised songs: deterministic, on their grid, timbres apart in feature space."""
import numpy as np
import pytest

from machinedancing.core.music import audio, synth
from machinedancing.core.model import windows


def test_deterministic_and_seeded():
    a = synth.synthesize_song(bpm=130.0, bars=4, sections=[0, 1, 2, 3], seed=5)
    b = synth.synthesize_song(bpm=130.0, bars=4, sections=[0, 1, 2, 3], seed=5)
    c = synth.synthesize_song(bpm=130.0, bars=4, sections=[0, 1, 2, 3], seed=6)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    y, sr, grid = a
    assert sr == 22050 and y.dtype == np.float32 and np.abs(y).max() == pytest.approx(0.9, rel=1e-5)
    assert grid.num_bars == 4 and grid.tempo_bpm() == pytest.approx(130.0, rel=1e-3)
    assert grid.bar_starts()[0] == pytest.approx(0.5)


def test_sections_layouts():
    np.testing.assert_array_equal(synth.bar_timbres(8, [1, 2]), [1, 1, 1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(synth.bar_timbres(3, [(0, 1), (3, 2)]), [0, 3, 3])
    np.testing.assert_array_equal(synth.bar_timbres(3, [4, 0, 2]), [4, 0, 2])
    with pytest.raises(ValueError):
        synth.bar_timbres(5, [0, 1])
    with pytest.raises(ValueError):
        synth.bar_timbres(2, [0, 9])


def test_kicks_fall_on_the_beats_and_downbeats_are_louder():
    y, sr, grid = synth.synthesize_song(bpm=120.0, bars=4, sections=[4], seed=0)
    low = np.convolve(y.astype(float), np.ones(64) / 64, mode="same")  # crude low-pass: the kick
    energy = [np.sum(low[int(t * sr):int(t * sr) + 2000] ** 2) for t in grid.times[:-1]]
    before = [np.sum(low[int(t * sr) - 2500:int(t * sr) - 500] ** 2) for t in grid.times[:-1]]
    assert np.all(np.array(energy) > 3 * np.array(before))
    energy = np.array(energy)
    assert energy[::4].min() > 1.5 * np.delete(energy, np.s_[::4]).max()


def test_timbres_separate_in_feature_space():
    """Bar-level feature windows cluster by timbre: nearest other-timbre far beyond within-timbre spread."""
    n = len(synth.TIMBRES)
    assert n >= 4
    ids = np.tile(np.arange(n), 4)
    y, sr, grid = synth.synthesize_song(bpm=128.0, bars=len(ids), sections=ids, seed=2)
    feats = audio.compute_features(y, sr)
    bars = np.arange(1, len(ids))
    w = windows.feature_windows(feats, grid, bars)[:, 16:, :16]  # the bar itself, MFCC part
    vec = w.mean(axis=1)  # raw MFCC (dB-scaled cepstra), the space the music GP sees
    labels = ids[bars]
    centroids = np.array([vec[labels == k].mean(0) for k in range(n)])
    within = max(np.linalg.norm(vec[labels == k] - centroids[k], axis=1).max() for k in range(n))
    between = min(np.linalg.norm(centroids[a] - centroids[b]) for a in range(n) for b in range(a + 1, n))
    assert between > 2.0 * within
    # nearest-centroid classification of every bar is right
    d = np.linalg.norm(vec[:, None] - centroids[None], axis=2)
    np.testing.assert_array_equal(d.argmin(1), labels)
