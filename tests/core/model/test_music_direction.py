# SPDX-License-Identifier: GPL-3.0-or-later
"""The music directs the dance (bundled model): repeats danced alike, loudness choosing the moves' energy,
every vocabulary's emission following the music, and the switches that turn it off."""
import numpy as np
import pytest
from scipy.stats import spearmanr

from machinedancing.core import pipeline
from machinedancing.core.evaluation import structure_measures as sm
from machinedancing.core.model.generation import song_bars
from machinedancing.core.model.move_distance import BAR_SAMPLES, pose_body_joints, window_distances
from machinedancing.core.model.song_plan import UNDIRECTED, Direction
from machinedancing.core.music import audio, bar_features, song_structure, synth

BPM = 120.0                       # a bar is exactly 2 s: 44100 samples, so passages can be copied sample for sample
PASSAGE = 8


@pytest.fixture(scope="module")
def model():
    return pipeline.resolve_model(None)


@pytest.fixture(scope="module")
def aaba():
    """An AABA song of 8-bar passages whose A passages are the same samples and whose B comes from another
    song (other notes, the same pitched instruments: no bar of the noise hats, which have no notes and
    sound alike wherever they play); its true grid."""
    y, sr, grid = synth.synthesize_song(bpm=BPM, bars=4 * PASSAGE, sections=[0, 2, 1, 3, 4, 1, 0, 2] * 4, seed=5)
    other, _, _ = synth.synthesize_song(bpm=BPM, bars=4 * PASSAGE, sections=[3, 4, 0, 1, 3, 4, 0, 1] * 4, seed=6)
    y = y.copy()
    start = np.round(grid.bar_starts()[:4 * PASSAGE + 1] * sr).astype(int)
    a = y[start[0]:start[PASSAGE]]
    for k in (1, 3):
        y[start[k * PASSAGE]:start[k * PASSAGE] + a.size] = a
    y[start[2 * PASSAGE]:start[3 * PASSAGE]] = other[start[2 * PASSAGE]:start[3 * PASSAGE]]
    return y, sr, grid


def bar_joints(dance, bars):
    """(N, 32, J, 3) the dance's FK body joints at 32 samples over each of ``bars``."""
    pos = np.asarray(bars, dtype=float)[:, None] + (np.arange(BAR_SAMPLES) + 0.5)[None, :] / BAR_SAMPLES
    frame = np.clip(dance.grid.position_to_time(pos) * dance.fps, 0, dance.pose.shape[0] - 1)
    i = np.floor(frame).astype(int)
    j = np.minimum(i + 1, dance.pose.shape[0] - 1)
    w = (frame - i)[..., None]
    pose = (1 - w) * dance.pose[i] + w * dance.pose[j]                # near enough between 30 fps frames
    return pose_body_joints(pose)


def passage_distances(dance, first, second):
    """Per bar, the distance of passage ``second``'s bars to passage ``first``'s (the last bar of each left
    out: it fades into what follows)."""
    a = bar_joints(dance, np.arange(first * PASSAGE, (first + 1) * PASSAGE - 1))
    b = bar_joints(dance, np.arange(second * PASSAGE, (second + 1) * PASSAGE - 1))
    return np.diag(window_distances(a, b))


def test_the_structure_finds_the_repeated_passages_at_their_bars(aaba):
    y, sr, grid = aaba
    mel, chroma = audio.mel_and_chroma(y, sr)
    bars = song_bars(grid, len(y) / sr)
    structure = song_structure.analyse_song(bar_features.bar_music(mel, chroma, grid, bars))
    index = {int(b): k for k, b in enumerate(bars)}
    root = np.arange(len(bars))
    for k in range(len(bars)):
        if structure.repeat_of[k] >= 0:
            root[k] = root[structure.repeat_of[k]]
    for passage in (1, 3):                 # every bar of the second and last A is the first A's bar
        for b in range(PASSAGE):
            assert root[index[passage * PASSAGE + b]] == root[index[b]], (passage, b)
    b_bars = [index[2 * PASSAGE + b] for b in range(PASSAGE)]
    a_roots = {root[index[b]] for b in range(PASSAGE)}
    assert not any(root[k] in a_roots for k in b_bars)             # B repeats no bar of A
    letters = {s.letter for s in structure.sections if s.start <= index[2 * PASSAGE] < s.stop}
    assert letters and letters != {s.letter for s in structure.sections if s.start <= index[0] < s.stop}


def test_repeats_are_danced_alike_mirrored_or_varied_and_b_differs(model, aaba):
    y, sr, grid = aaba
    same = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False)
    for passage in (1, 3):
        assert np.max(passage_distances(same, 0, passage)) < 0.05
    assert np.min(passage_distances(same, 0, 2)) > 0.5              # B is danced with other moves
    for mode in ("mirror", "vary"):
        other = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False,
                                           direction=Direction(repeat_mode=mode))
        assert np.array_equal(other.vocab, same.vocab)             # the same moves chosen ...
        assert np.median(passage_distances(other, 0, 1)) > 0.2      # ... danced otherwise at the repeat
        assert np.max(passage_distances(other, 0, 0)) == 0.0 or mode == "vary"
    mirrored = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False,
                                          direction=Direction(repeat_mode="mirror"))
    assert np.max(passage_distances(mirrored, 0, 3)) < 0.05          # the third A is upright again
    off = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False,
                                     direction=Direction(follow_repeats=False))
    assert np.median(passage_distances(off, 0, 1)) > 0.2             # without repeats: no copy


@pytest.fixture(scope="module")
def quiet_and_loud():
    """48 bars of alternating quiet (-20 dB) and loud 8-bar sections; its true grid and bar gains."""
    y, sr, grid = synth.synthesize_song(bpm=BPM, bars=48, sections=[(k % 5, 8) for k in range(6)], seed=11)
    bar = np.floor(grid.time_to_position(np.arange(y.size) / sr)).astype(int)
    gain = np.where((bar // 8) % 2 == 0, 0.1, 1.0)
    return (y * gain).astype(np.float32), sr, grid


def test_loud_sections_are_danced_livelier(model, quiet_and_loud):
    y, sr, grid = quiet_and_loud
    dance = pipeline.dance_for_samples(y, sr, beats=grid, model=model)
    joints = sm.DanceJoints.of_generated(dance)
    bars = np.arange(48)
    speed = sm.bar_speeds(joints, grid, bars)
    music = sm.bar_music_of(y, sr, grid, bars)
    assert spearmanr(music.loudness, speed).correlation >= 0.6
    loud = (bars // 8) % 2 == 1
    assert speed[loud].mean() >= 1.3 * speed[~loud].mean()
    flat = pipeline.dance_for_samples(y, sr, beats=grid, model=model, direction=Direction(follow_energy=False))
    flat_speed = sm.bar_speeds(sm.DanceJoints.of_generated(flat), grid, bars)
    assert flat_speed[loud].mean() < 1.3 * flat_speed[~loud].mean()  # the link, not the song, does it


def test_every_vocabularys_emission_follows_the_music(model, quiet_and_loud):
    y, sr, grid = quiet_and_loud
    """What decides between vocabularies is the emission of one against the others: per bar, each
    vocabulary's emission above the median vocabulary's.  It must change from bar to bar for every one."""
    def relative(dance):
        e = dance.emission[:, model.generated_vocabularies]
        return e - np.median(e, axis=1, keepdims=True)

    dance = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False)
    assert np.all(relative(dance).std(axis=0) > 0.1)                  # nats over the song's bars
    undirected = pipeline.dance_for_samples(y, sr, beats=grid, model=model, plant=False, direction=UNDIRECTED)
    flat = relative(undirected).std(axis=0) < 1e-9                    # the paper's: the same in every bar ...
    assert flat.sum() > model.generated_vocabularies.sum() // 2       # ... for every vocabulary no pair taught


def test_silence_level_constant_music_gets_another_path(model, quiet_and_loud):
    y, sr, grid = quiet_and_loud
    duration = y.size / sr
    mel, chroma = audio.mel_and_chroma(y, sr)
    features = audio.compute_features(y, sr, mel_power=mel)
    bars = song_bars(grid, duration)
    music = bar_features.bar_music(mel, chroma, grid, bars)
    dance = model.generate(features, grid, duration, bar_music=music)
    silence = np.full_like(mel, 1e-10)                                # what a silent song's STFT gives
    quiet_features = audio.compute_features(np.zeros(8), sr, mel_power=silence)
    quiet_music = bar_features.bar_music(silence, np.zeros_like(chroma), grid, bars)
    constant = model.generate(quiet_features, grid, duration, bar_music=quiet_music)
    assert np.mean(constant.vocab != dance.vocab) >= 0.5


def test_both_switches_off_give_the_papers_path(model, quiet_and_loud):
    y, sr, grid = quiet_and_loud
    duration = y.size / sr
    mel, chroma = audio.mel_and_chroma(y, sr)
    features = audio.compute_features(y, sr, mel_power=mel)
    music = bar_features.bar_music(mel, chroma, grid, song_bars(grid, duration))
    paper = model.generate(features, grid, duration)                  # no structure at all: eq. (11) + Viterbi
    off = model.generate(features, grid, duration, bar_music=music, direction=UNDIRECTED)
    assert np.array_equal(off.vocab, paper.vocab)
    np.testing.assert_array_equal(off.pose, paper.pose)
    directed = model.generate(features, grid, duration, bar_music=music)
    assert not np.array_equal(directed.vocab, paper.vocab)


def test_a_bad_repeat_mode_is_refused():
    with pytest.raises(ValueError, match="repeat mode"):
        Direction(repeat_mode="twice")

