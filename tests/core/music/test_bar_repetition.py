# SPDX-License-Identifier: GPL-3.0-or-later
"""The repetition check of bar-phase changes: repeated music keeps its bar position."""
import numpy as np

from machinedancing.core.music import bar_repetition
from machinedancing.core.music.beat_tracking import BeatPath

PERIOD = 20                                            # frames per beat
RATE = 43.0


def song_timbre(material, seed=0, d=8):
    """(F, d) frames of beats whose timbre is ``patterns[id]`` for each beat id of ``material``, and (B,) frames."""
    rng = np.random.default_rng(seed)
    ids = np.asarray(material)
    patterns = rng.standard_normal((ids.max() + 1, d))
    frames = PERIOD * np.arange(len(ids))
    timbre = np.repeat(patterns[ids], PERIOD, axis=0) + 0.05 * rng.standard_normal((len(ids) * PERIOD, d))
    return timbre, frames


def path(frames, positions):
    return BeatPath(np.asarray(frames), np.asarray(positions), np.zeros(len(frames), int), 1.0)


def bar_positions(counts):
    return np.concatenate([np.arange(n) for n in counts])


def test_a_repeated_passage_is_found_at_its_lag():
    a, b = np.arange(24), 24 + np.arange(16)
    timbre, frames = song_timbre(np.concatenate([a, b, a, b]))
    starts, lags, similarity = bar_repetition.repeated_windows(bar_repetition.beat_means(timbre, frames))
    assert len(starts) >= 8
    assert np.all(lags == 40) and np.all(similarity > 0.9)
    assert starts.min() == 0 and starts.max() == 40 - bar_repetition.WINDOW_BEATS


def test_a_phase_change_the_repetitions_deny_is_dropped():
    """A B A B on one 4/4 grid (A comes back 40 beats later): a path that moves the bar one beat at beat 50
    gives the repeated beats other bar positions; the path without the change is kept."""
    a, b = np.arange(24), 24 + np.arange(16)
    timbre, frames = song_timbre(np.concatenate([a, b, a, b]))
    steady = path(frames, np.arange(len(frames)) % 4)
    moved = np.arange(len(frames)) % 4
    moved[50:] = (moved[50:] + 1) % 4
    chosen = bar_repetition.prefer_repeating(timbre, RATE, path(frames, moved), steady)
    assert chosen is steady


def test_a_real_two_beat_bar_is_kept():
    """B has a 2/4 bar, so A comes back 42 beats later (2 mod 4): the decoded bars with the short bar agree with
    the repetitions, the steady grid does not."""
    a, b = np.arange(24), 24 + np.arange(18)
    timbre, frames = song_timbre(np.concatenate([a, b, a, b]))
    counts = ([4] * 6 + [4, 4, 2, 4, 4]) * 2
    decoded = path(frames, bar_positions(counts))
    steady = path(frames, np.arange(len(frames)) % 4)
    assert bar_repetition.prefer_repeating(timbre, RATE, decoded, steady) is decoded


def test_without_repetitions_the_decoded_path_stays():
    rng = np.random.default_rng(3)
    timbre = rng.standard_normal((80 * PERIOD, 8))
    frames = PERIOD * np.arange(80)
    moved = np.arange(80) % 4
    moved[40:] = (moved[40:] + 1) % 4
    decoded = path(frames, moved)
    assert bar_repetition.prefer_repeating(timbre, RATE, decoded, path(frames, np.arange(80) % 4)) is decoded
