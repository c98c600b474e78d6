# SPDX-License-Identifier: GPL-3.0-or-later
"""The scores of evaluate-beats: F-measure, half-tempo F, metrical level, downbeat F, off runs."""
import numpy as np
import pytest

from machinedancing.core.music import beat_evaluation as ev
from machinedancing.core.music.beats import BeatGrid

REF = 0.5 * np.arange(200)                      # 120 BPM for 100 s


def test_f_measure_counts_one_to_one_pairs_within_70_ms():
    assert ev.f_measure(REF, REF) == 1.0
    assert ev.f_measure(REF + 0.069, REF) == 1.0 and ev.f_measure(REF + 0.071, REF) == 0.0
    doubled = np.sort(np.concatenate([REF, REF + 0.25]))           # every reference beat and one between
    assert ev.f_measure(doubled, REF) == pytest.approx(2 / 3, abs=0.01)
    assert ev.f_measure(REF[::2], REF) == pytest.approx(2 / 3, abs=0.01)
    assert ev.f_measure([], REF) == 0.0
    # the first 5 s are not scored, nor detections beyond the reference's span
    assert ev.f_measure(np.concatenate([[0.1, 0.3], REF, REF[-1] + 0.5 * np.arange(1, 20)]), REF) == 1.0


def test_half_tempo_f_takes_the_better_phase():
    assert ev.beat_f_half(REF[1::2], REF) == 1.0 and ev.beat_f_half(REF[::2], REF) == 1.0
    flipped = np.concatenate([REF[:100:2], REF[101::2]])           # half tempo, phase flips half-way
    assert ev.beat_f_half(flipped, REF) == pytest.approx(0.5, abs=0.03)


def test_levels_and_downbeats_at_the_detected_level():
    assert ev.metrical_level(170.3, 170.0) == 1.0 and ev.metrical_level(85.5, 170.0) == 0.5
    assert ev.metrical_level(113.5, 170.0) == pytest.approx(113.5 / 170.0)
    bars = REF[::4]
    assert ev.downbeat_f(bars, bars, 1.0) == 1.0
    assert ev.downbeat_f(bars[1::2], bars, 0.5) == 1.0             # half tempo: every other bar, either one
    assert ev.downbeat_f(bars[::2] + 0.5, bars, 0.5) == 0.0
    assert ev.downbeat_f(bars, bars, 2 / 3) == 0.0


def test_longest_off_run():
    det = REF.copy()
    det[40:52] += 0.25                                             # twelve beats on the off-beat
    det[80:83] += 0.1
    assert ev.longest_off_run(det, REF) == 12
    two_thirds = 0.75 * np.arange(120)                             # every other beat between two real ones
    assert ev.longest_off_run(two_thirds, REF) == 1
    assert ev.longest_off_run(REF, REF) == 0


def test_score_beats_on_a_grid():
    grid = BeatGrid(REF, np.arange(200) / 4.0)
    s = ev.score_beats(REF[::2], REF[::8], 60.0, grid)
    assert (s.level, s.beat_f_half, s.downbeat_f, s.longest_off_run) == (0.5, 1.0, 1.0, 0)
    assert s.beat_f_best == 1.0 and s.beat_f == pytest.approx(2 / 3, abs=0.01)
    table = ev.format_table([ev.SongResult("x", 100.0, s, None, 0.1)])
    assert "| x | 120.0 | 60.0 (½) | 0.67 | 1.00 | **1.00** | 1.00 | 0 |" in table and "librosa" not in table
