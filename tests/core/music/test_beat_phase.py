# SPDX-License-Identifier: GPL-3.0-or-later
"""The half-beat phase: the alternate-beat score, the stress songs (eighth-note chugs, off-beat hats,
syncopated pushes) tracked on the beat, and what the tracker did on them without the phase score."""
import numpy as np
import pytest

from machinedancing.core.music import audio, beat_evaluation, beat_phase, beat_tracking, synth
from machinedancing.core.music.beat_evidence import SongFeatures
from machinedancing.core.music.beats import BeatGrid


def features_of(y, sr):
    return SongFeatures.from_mel_db(audio.power_to_db(audio.mel_power_spectrogram(y, sr)), sr / audio.HOP_LENGTH)


def scores(found, truth):
    grid = BeatGrid.from_beats(found.times, found.bar_positions == 0)
    return beat_evaluation.score_beats(grid.times, grid.bar_starts(), found.tempo_bpm, truth)


# --------------------------------------------------------------------------- the score

def test_alternate_max_counts_a_backbeat_whose_other_beats_are_masked():
    cues = np.zeros((100, 1))
    beats = np.arange(0, 96, 8)
    cues[beats[1::2], 0] = 2.0                      # every other beat loud, the beats between silent
    offbeats = beats + 4
    cues[offbeats, 0] = 1.2                         # every off-beat, louder than the beats on average
    assert beat_phase.alternate_max(cues, beats)[0] == pytest.approx(2.0)
    assert beat_phase.alternate_max(cues, offbeats)[0] == pytest.approx(1.2)
    assert cues[beats, 0].mean() < cues[offbeats, 0].mean()          # the plain mean prefers the off-beat


def test_half_beat_choice_and_parity_follow_the_score():
    weights = beat_phase.PhaseWeights(beat=1.0, backbeat=0.0, low=0.0)
    cues = np.zeros((400, 3))
    cues[10::20, 0] = 1.0                             # beats every 20 frames from frame 10
    assert beat_phase.half_beat_choice(cues, 0.0, 20.0, 0, 400, weights) == 10.0
    assert beat_phase.half_beat_choice(cues, 10.0, 20.0, 0, 400, weights) == 10.0
    held = beat_phase.PhaseWeights(beat=1.0, backbeat=0.0, low=0.0, margin=2.0)
    assert beat_phase.half_beat_choice(cues, 0.0, 20.0, 0, 400, held) == 0.0   # not by more than the margin
    frames = np.arange(0, 400, 10)                     # a level twice as fast: every other one is a beat
    assert beat_phase.better_parity(cues, frames, weights) == 1
    assert beat_phase.better_parity(np.zeros((400, 3)), frames, weights) is None


# --------------------------------------------------------------------------- the stress songs

@pytest.fixture(scope="module")
def stress_features():
    out = {}
    for name in synth.STRESS_SONGS:
        y, sr, truth = synth.stress_song(name)
        out[name] = (features_of(y, sr), truth)
    return out


def test_stress_songs_are_what_they_say():
    """Chugs on every eighth, the kick on 1 and 3 and the snare on 2 and 4 (the low and the snare band)."""
    y, sr, truth = synth.synthesize_rock_song(bpm=140.0, bars=8, parts=synth.RockParts())
    f = features_of(y, sr)
    eighths = np.round(np.r_[truth.times, (truth.times[:-1] + truth.times[1:]) / 2] * f.frame_rate).astype(int)
    eighths = np.sort(eighths)[2:-2]
    assert f.onset[eighths].min() > 3 * np.median(f.onset)                 # every eighth is an onset
    beat_frames = np.round(truth.times * f.frame_rate).astype(int)[1:-1]
    low = f.low_onset[beat_frames]
    snare = f.snare_onset[beat_frames]
    odd = (np.arange(1, len(beat_frames) + 1) % 2 == 1)                     # beats 2 and 4
    assert low[~odd].mean() > 1.3 * low[odd].mean() and snare[odd].mean() > 1.3 * snare[~odd].mean()


@pytest.mark.parametrize("name", ["pushes_140", "buried_drums_stabs_150", "syncopated_95"])
def test_without_the_phase_score_the_tracker_sits_on_the_off_beat(stress_features, name):
    """What the stress songs stress: the tracker before the phase score (its weights 0) lost the beat."""
    features, truth = stress_features[name]
    off = beat_tracking.TrackerSettings(phase=beat_phase.PhaseWeights(beat=0.0, backbeat=0.0))
    s = scores(beat_tracking.track(features, off), truth)
    assert s.beat_f < 0.1 and s.longest_off_run > 100


@pytest.mark.parametrize("name", list(synth.STRESS_SONGS))
def test_stress_songs_are_tracked_on_the_beat(stress_features, name):
    features, truth = stress_features[name]
    found = beat_tracking.track(features)
    s = scores(found, truth)
    assert s.level == 1.0 and found.tempo_bpm == pytest.approx(truth.tempo_bpm(), rel=0.01)
    assert s.beat_f >= 0.95 and s.longest_off_run <= 4
