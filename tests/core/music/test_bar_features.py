# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-bar music descriptors: chroma from the STFT, beats' MFCC, loudness, onsets; the bar distance."""
import numpy as np

from machinedancing.core.music import audio, bar_features, synth
from machinedancing.core.music.beats import BeatGrid


def tone(freq, seconds=1.0, sr=audio.SAMPLE_RATE):
    t = np.arange(int(seconds * sr)) / sr
    return (0.3 * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def test_chroma_finds_the_pitch_class_of_a_tone():
    for freq, pitch_class in ((440.0, 9), (261.63, 0), (196.0, 7), (1318.5, 4)):
        _, chroma = audio.mel_and_chroma(tone(freq))
        assert int(np.argmax(chroma[5:-5].mean(axis=0))) == pitch_class, freq


def test_mel_of_the_shared_pass_is_the_mel_spectrogram():
    y = tone(330.0, 2.0) + tone(110.0, 2.0)
    mel, _ = audio.mel_and_chroma(y)
    np.testing.assert_array_equal(mel, audio.mel_power_spectrogram(y))


def test_bar_descriptors_follow_the_song():
    """A song whose bars alternate quiet (-20 dB) and loud: loudness and flux per bar follow, onsets per
    beat and the accents on the beats stay; a bar partly before the song is covered in part."""
    sr = audio.SAMPLE_RATE
    n_bars = 8
    y, _, grid = synth.synthesize_song(bpm=120.0, bars=n_bars, sections=[0], seed=1)
    gain = np.where(grid.time_to_position(np.arange(len(y)) / sr) % 2 < 1, 0.1, 1.0)
    mel, chroma = audio.mel_and_chroma((y * gain).astype(np.float32))
    music = bar_features.bar_music(mel, chroma, grid, np.arange(-1, n_bars + 1))
    assert music.chroma.shape == (n_bars + 2, 4, 12) and music.mfcc.shape == (n_bars + 2, 4, 13)
    assert abs(music.coverage[0] - 0.25) < 0.02 and music.coverage[1:-1].min() > 0.95   # 0.5 s lead-in of a 2 s bar
    quiet, loud = np.arange(1, n_bars + 1, 2), np.arange(2, n_bars + 2, 2)
    assert music.loudness[loud].min() > music.loudness[quiet].max() + 10.0
    assert music.flux[loud].min() > music.flux[quiet].max()
    assert np.all(music.onsets[1:-1] >= 1.0)                         # the kick on every beat at least
    assert np.all(np.argmax(music.accents[1:-1], axis=1) % 2 == 0)   # strongest on a beat, not between


def test_repeated_bars_are_near_and_others_far():
    """Identical audio in bars 0-3 and 8-11 (an A passage twice): their distance is far below the others'."""
    y, sr, truth = synth.synthesize_song(bpm=120.0, bars=12, sections=[0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1],
                                         seed=3)
    a = slice(int(truth.bar_starts()[0] * sr), int(truth.bar_starts()[4] * sr))
    y = y.copy()
    y[int(truth.bar_starts()[8] * sr):int(truth.bar_starts()[8] * sr) + (a.stop - a.start)] = y[a]
    mel, chroma = audio.mel_and_chroma(y)
    music = bar_features.bar_music(mel, chroma, truth, np.arange(12))
    d = bar_features.music_distance(music)
    blocks = bar_features.block_distance(d)
    assert blocks[0, 8] < 0.1 * np.median(blocks[~np.eye(len(blocks), dtype=bool)])
    np.testing.assert_allclose(d, d.T)
    assert np.all(np.diag(d) == 0.0)
