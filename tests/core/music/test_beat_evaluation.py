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


def test_confidence_counts_how_unsure_beats_meet_the_errors():
    det = REF.copy()
    det[40:52] += 0.25                                             # twelve beats on the off-beat
    unsure = np.zeros(len(det), bool)
    unsure[38:50] = True                                           # ten of them flagged, and two good beats
    c = ev.confidence_of(det, unsure, REF)
    assert (c.errors, c.errors_unsure, c.unsure) == (12, 10, 12)
    assert c.beats == int(np.sum(REF >= 5.0))                       # the first 5 s are not scored
    table = ev.format_confidence([ev.SongResult("x", 100.0, ev.score_beats(det, None, 120.0, BeatGrid(REF, np.arange(200) / 4.0)),
                                                None, 0.1, c)])
    assert "| x | 190 | 12 (6%) | 12 | 10 (83%) | 83% |" in table


def test_the_fit_takes_the_best_mean_and_the_defaults_on_a_tie():
    from machinedancing.core.music import beat_refit

    def s(beat, down):
        return ev.BeatScores(120.0, 120.0, 1.0, beat, beat, down, 0)

    table = [[s(0.9, 0.9), s(0.5, 0.5), s(1.0, 1.0)],              # the defaults
             [s(0.9, 0.9), s(1.0, 1.0), s(1.0, 1.0)],              # better on song 1 only
             [s(0.9, 0.9), s(0.5, 0.5), s(1.0, 1.0)]]              # the same as the defaults
    assert beat_refit.fit(table, [0, 2]) == 0 and beat_refit.fit(table, [0, 1, 2]) == 1
    assert beat_refit.fit(table, [1]) == 1
    settings = beat_refit.candidates()
    assert settings[0] == beat_refit.TrackerSettings() and len(settings) == len(set(settings))
    assert beat_refit.describe(settings[0]) == "backbeat 1, low 0, skip_cost 6"
