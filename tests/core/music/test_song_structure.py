# SPDX-License-Identifier: GPL-3.0-or-later
"""The song's structure bar by bar: intensity quantiles, repeats only where the music repeats, section edges."""
import numpy as np

from machinedancing.core.music import song_structure
from machinedancing.core.music.bar_features import BarMusic


def bar_music(n, *, seed=0, loudness=None, chroma=None, mfcc=None):
    rng = np.random.default_rng(seed)
    return BarMusic(bars=np.arange(n), chroma=rng.random((n, 4, 12)) if chroma is None else chroma,
                    mfcc=rng.normal(0, 10, (n, 4, 13)) if mfcc is None else mfcc,
                    loudness=np.full(n, -10.0) if loudness is None else np.asarray(loudness, float),
                    flux=np.ones(n), onsets=np.ones(n), accents=np.ones((n, 8)), coverage=np.ones(n))


def test_constant_music_sits_at_the_middle_and_quiet_and_loud_span_the_range():
    assert np.allclose(song_structure.bar_intensity(bar_music(32)), 0.5)
    loud = np.where((np.arange(32) // 8) % 2, -5.0, -25.0)            # 20 dB apart, 8 bars each
    q = song_structure.bar_intensity(bar_music(32, loudness=loud))
    inner = np.r_[2:6, 10:14, 18:22, 26:30]                           # away from the smoothed edges
    assert np.all(q[inner][np.repeat([0, 1, 0, 1], 4) == 1] > 0.7)
    assert np.all(q[inner][np.repeat([0, 1, 0, 1], 4) == 0] < 0.3)
    wobble = -10.0 + 0.3 * np.random.default_rng(1).standard_normal(32)   # a song of even level
    assert np.ptp(song_structure.bar_intensity(bar_music(32, loudness=wobble))) < 0.7


def test_music_that_does_not_repeat_has_no_repeats_and_one_that_does_has_them_at_its_bars():
    assert np.all(song_structure.analyse_song(bar_music(48, seed=3)).repeat_of == -1)
    music = bar_music(48, seed=4)
    chroma, mfcc = music.chroma.copy(), music.mfcc.copy()
    chroma[24:32], mfcc[24:32] = chroma[4:12], mfcc[4:12]            # bars 24-31 repeat bars 4-11
    found = song_structure.analyse_song(bar_music(48, seed=4, chroma=chroma, mfcc=mfcc)).repeat_of
    np.testing.assert_array_equal(found[24:32], np.arange(4, 12))
    # away from the passage nothing repeats (a bar right beside it may join it where it happens to
    # resemble the bar beside the first occurrence: the blocks around it are three-quarters a repeat)
    assert np.all(found[:23] == -1) and np.all(found[33:] == -1)


def test_a_repeated_passage_starts_and_ends_a_section():
    repeat_of = np.full(40, -1)
    repeat_of[16:24] = np.arange(0, 8)                                # bars 16-23 repeat 0-7
    assert song_structure.repeat_run_edges(repeat_of) == [16, 24]
    repeat_of[30:32] = [2, 3]                                         # too short to be a passage
    assert song_structure.repeat_run_edges(repeat_of) == [16, 24]
