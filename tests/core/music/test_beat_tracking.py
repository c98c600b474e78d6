# SPDX-License-Identifier: GPL-3.0-or-later
"""The beat + bar tracker: synthesised songs with known beats and bars, the decoder on its own,
and the real songs of ../shared/data/music against their charts (Muldjord, CC BY-SA 3.0)."""
import numpy as np
import pytest

from machinedancing.core.music import audio, beat_evaluation, beat_tracking, beats, synth
from machinedancing.core.music.beats import BeatGrid


def nearest(found, truth):
    """(len(found),) signed distance of each found time to the nearest true time."""
    d = np.asarray(found)[:, None] - np.asarray(truth)[None, :]
    return d[np.arange(len(found)), np.abs(d).argmin(axis=1)]


def song(seed=0, bars=24, **kw):
    rng = np.random.default_rng(seed)
    return synth.synthesize_song(bars=bars, sections=rng.integers(0, 5, bars), seed=seed, **kw)


# --------------------------------------------------------------------------- synthesised songs

def test_a_tempo_change_is_followed():
    y, sr, truth = song(seed=5, bpm=[120.0] * 12 + [144.0] * 12)
    grid = beats.detect_beats(y, sr)
    assert np.abs(nearest(grid.times, truth.times)).max() < 0.030
    assert len(grid.times) >= len(truth.times) - 2
    change = truth.bar_starts()[12]
    for lo, hi, bpm in ((0.0, change - 1.0, 120.0), (change + 1.0, 99.0, 144.0)):
        sel = grid.times[(grid.times > lo) & (grid.times < hi)]
        assert 60.0 / np.median(np.diff(sel)) == pytest.approx(bpm, rel=0.01)
    assert np.abs(nearest(grid.bar_starts(), truth.bar_starts())).max() < 0.030


def test_a_gradual_tempo_change_is_followed():
    y, sr, truth = song(seed=6, bpm=np.linspace(110.0, 130.0, 24))
    grid = beats.detect_beats(y, sr)
    assert np.abs(nearest(grid.times, truth.times)).max() < 0.035
    assert np.abs(nearest(grid.bar_starts(), truth.bar_starts())).max() < 0.035


def test_a_fast_song_is_danced_at_half_tempo_on_beats_1_and_3():
    y, sr, truth = song(seed=7, bpm=200.0, bars=32)
    tracking = beats.track_beats(y, sr)
    assert tracking.halved and tracking.tempo_bpm == pytest.approx(100.0, rel=0.01)
    grid = tracking.grid
    on_13 = truth.times[np.abs(2 * truth.positions - np.round(2 * truth.positions)) < 1e-6]
    assert np.abs(nearest(grid.times, on_13)).max() < 0.030              # never on beats 2 and 4
    assert np.abs(nearest(grid.bar_starts(), truth.bar_starts())).max() < 0.030
    # asked for the song's own tempo, it tracks it and does not halve
    given = beats.track_beats(y, sr, bpm=200.0)
    assert not given.halved and given.tempo_bpm == pytest.approx(200.0, rel=0.01)
    assert np.abs(nearest(given.grid.times, truth.times)).max() < 0.030


@pytest.mark.parametrize("accent", [1.0, 2.0])
def test_syncopated_offbeat_accents_do_not_flip_the_phase(accent):
    """A chord stab on every off-beat, up to twice as loud as the kick on the beat."""
    y, sr, truth = song(seed=8, bpm=128.0, offbeat_accents=accent)
    grid = beats.detect_beats(y, sr)
    errors = nearest(grid.times, truth.times)
    assert np.abs(errors).max() < 0.030                                   # all on the beat ...
    assert len(grid.times) >= len(truth.times) - 2                        # ... and every beat there
    assert np.abs(nearest(grid.bar_starts(), truth.bar_starts())).max() < 0.030


@pytest.mark.parametrize("short", [2, 3])
def test_bars_stay_right_after_a_short_bar(short):
    counts = [4] * 10 + [short] + [4] * 13
    y, sr, truth = song(seed=9, bpm=126.0, beats_per_bar=counts)
    grid = beats.detect_beats(y, sr)
    assert np.abs(nearest(grid.times, truth.times)).max() < 0.030
    assert np.abs(nearest(grid.bar_starts(), truth.bar_starts())).max() < 0.030
    assert len(grid.bar_starts()) >= len(truth.bar_starts()) - 1


# --------------------------------------------------------------------------- the decoder

def test_viterbi_finds_the_beats_the_bars_and_the_tempo():
    rate = 43.0
    evidence = np.full((600, 4), -1.0)
    beat_frames = 15 + 20 * np.arange(28)
    evidence[beat_frames] += 3.0
    evidence[beat_frames[::4], 0] += 2.0                                  # every 4th is a bar start
    tempi = beat_tracking.TempoStates.spanning(60.0, 240.0, rate)
    path = beat_tracking.viterbi_beats(evidence, tempi)
    np.testing.assert_array_equal(path.frames, beat_frames)
    np.testing.assert_array_equal(path.bar_positions, np.arange(28) % 4)
    assert 60.0 * rate / 20.0 == pytest.approx(np.median(tempi.bpm[path.tempo_states]), rel=0.02)


def test_viterbi_gives_no_beats_without_evidence():
    tempi = beat_tracking.TempoStates.spanning(60.0, 240.0, 43.0)
    path = beat_tracking.viterbi_beats(np.full((300, 4), -0.5), tempi)
    assert len(path.frames) == 0


def test_the_constant_grid_fit_recovers_period_and_phase():
    period, phase = 17.37, 5.2
    frames = np.arange(4000)
    d = np.abs(((frames - phase) / period + 0.5) % 1.0 - 0.5) * period
    score = np.exp(-0.5 * d ** 2) + 0.1 * np.random.default_rng(0).standard_normal(4000)
    fit_period, fit_phase = beat_tracking.fit_constant_grid(score, 0, 3999, period * 1.008)
    assert fit_period == pytest.approx(period, rel=2e-4)
    assert abs(((fit_phase - phase) / period + 0.5) % 1.0 - 0.5) * period < 0.3


def test_halving_keeps_the_bar_starts_with_the_stronger_evidence():
    frames = 10 + 20 * np.arange(33)
    path = beat_tracking.BeatPath(frames, np.arange(33) % 4, np.zeros(33, int), 0.0)
    bar_score = np.zeros(700)
    bar_score[frames[4::8]] = 1.0                                         # odd bars are the real ones
    halved = beat_tracking.halve_tempo(path, bar_score)
    np.testing.assert_array_equal(halved.frames, frames[::2])
    np.testing.assert_array_equal(halved.frames[halved.bar_positions == 0], frames[4::8])


# --------------------------------------------------------------------------- real songs

MUSIC = ("armygeddon", "chaos_god", "internal_degeneration", "mutilated_mime")


@pytest.fixture(scope="module")
def tracked(shared_data):
    """{name: (song samples, sr, reference grid, BeatTracking)} for the songs of ../shared/data/music."""
    out = {}
    for name in MUSIC:
        y, sr = audio.load_audio(shared_data / "music" / f"{name}.ogg")
        out[name] = (y, sr, beats.read_beats_file(shared_data / "music" / f"{name}.beats.txt"), beats.track_beats(y, sr))
    return out


def _scores(tracking, reference):
    return beat_evaluation.score_beats(tracking.grid.times, tracking.grid.bar_starts(), tracking.tempo_bpm, reference)


@pytest.mark.parametrize("name", MUSIC)
def test_real_songs_beats_at_the_charts_level_or_half(tracked, name):
    _, _, reference, tracking = tracked[name]
    s = _scores(tracking, reference)
    assert s.level in (1.0, 0.5)                                          # never 2/3 or 4/3 of the beat
    assert s.beat_f_best >= 0.9
    assert s.longest_off_run <= 8
    assert abs(tracking.tempo_bpm / (s.level * s.reference_bpm) - 1.0) < 0.003


@pytest.mark.parametrize("name", MUSIC)
def test_real_songs_bar_starts(tracked, name):
    _, _, reference, tracking = tracked[name]
    assert _scores(tracking, reference).downbeat_f >= 0.7


def test_mutilated_mime_has_one_bar_phase_on_the_corrected_chart(tracked):
    """mutilated_mime's chart was one 4/4 grid whose measures started a beat before the music's bars (its
    own chords fall 48 % on its second beat); ../shared now marks them one beat later. The song has no odd
    bar: its repeated passages come back whole bars later, and held to one bar phase by them the tracker
    puts every bar start on the corrected chart's bar starts (without the repetition check it followed the
    old chart for 24 s, then moved by a 3- and a 2-beat bar)."""
    _, _, reference, tracking = tracked["mutilated_mime"]
    assert np.all(np.diff(np.flatnonzero(tracking.grid.is_bar_start())) == 4)
    assert beat_evaluation.f_measure(tracking.grid.bar_starts(), reference.bar_starts()) >= 0.9
    earlier = BeatGrid.from_beats(reference.times, np.roll(reference.is_bar_start(), -1)).bar_starts()
    assert beat_evaluation.f_measure(tracking.grid.bar_starts(), earlier) <= 0.1  # the old, one-beat-early chart


@pytest.mark.parametrize("name", MUSIC)
def test_every_minute_of_a_song_has_the_whole_songs_tempo_level(tracked, name):
    y, sr, _, whole = tracked[name]
    for start in np.arange(0.0, len(y) / sr - 60.0, 30.0):
        minute = y[int(start * sr):int((start + 60.0) * sr)]
        part = beats.track_beats(minute, sr)
        assert part.tempo_bpm == pytest.approx(whole.tempo_bpm, rel=0.01), f"{name} from {start:.0f} s"


def test_wavefile_keeps_its_beats_and_bars(shared_mmd):
    from pathlib import Path

    reference = beats.read_beats_file(Path(__file__).resolve().parents[3] / "training" / "wavefile_short.beats.txt")
    y, sr = audio.load_audio(shared_mmd / "wavefile_short.mp3")
    tracking = beats.track_beats(y, sr)
    s = _scores(tracking, reference)
    assert s.level == 1.0 and 134.0 < tracking.tempo_bpm < 137.0
    assert s.beat_f >= 0.95 and s.downbeat_f >= 0.9 and s.longest_off_run <= 2
