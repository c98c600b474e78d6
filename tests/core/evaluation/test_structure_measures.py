# SPDX-License-Identifier: GPL-3.0-or-later
"""structure_measures: issue 20's measure on dances and music built to have (or lack) a structure."""
import numpy as np
import pytest

from machinedancing.core.evaluation import structure_measures as sm
from machinedancing.core.music import beats
from machinedancing.core.music.bar_features import BarMusic

BPM = 120.0          # a bar is 2 s = 60 frames at 30 fps: frame steps never straddle a bar line
J = len(sm._BODY)


def _grid(n_bars: int) -> beats.BeatGrid:
    return beats.BeatGrid.from_bpm(BPM, 0.0, n_bars * 240.0 / BPM)


def _music(identity, seed: int = 0, noise: float = 0.02) -> BarMusic:
    """BarMusic whose bar n sounds like ``identity[n]`` (bars of one identity alike, up to ``noise``)."""
    identity = np.asarray(identity)
    rng = np.random.default_rng(seed)
    ids = np.unique(identity)
    chroma = {i: rng.random((4, 12)) for i in ids}
    mfcc = {i: rng.normal(0, 10, (4, 13)) for i in ids}
    n = identity.size
    return BarMusic(bars=np.arange(n), chroma=np.stack([chroma[i] for i in identity]) + noise * rng.random((n, 4, 12)),
                    mfcc=np.stack([mfcc[i] for i in identity]) + noise * rng.normal(size=(n, 4, 13)),
                    loudness=rng.normal(-20, 3, n), flux=np.ones(n), onsets=np.ones(n), accents=np.ones((n, 8)),
                    coverage=np.ones(n))


def _dance(moves, grid, n_bars: int, seed: int = 0, wander: float = 0.0, duration=None) -> sm.DanceJoints:
    """Joints at 30 fps over [0, ``duration``] (default: the bars, from 0): in bar n, every joint swings along
    its own direction by the move ``moves[n]``; each bar danced ``wander`` (random, per bar) units elsewhere
    on the stage."""
    rng = np.random.default_rng(seed)
    moves = np.asarray(moves)
    kinds = {int(m): np.random.default_rng([seed, int(m)]) for m in np.unique(moves)}   # a move is its number
    direction = {m: r.normal(0, 1.0, (J, 3)) for m, r in kinds.items()}
    phase = {m: r.uniform(0, 2 * np.pi, J) for m, r in kinds.items()}
    offset = np.zeros((n_bars, 3))
    offset[:, [0, 2]] = wander * rng.normal(size=(n_bars, 2))
    times = np.arange(int((n_bars * 240.0 / BPM if duration is None else duration) * 30) + 1) / 30.0
    pos = grid.time_to_position(times)
    bar = np.clip(np.floor(pos).astype(int), 0, n_bars - 1)
    rest = np.random.default_rng(99).normal(0, 5, (J, 3))
    joints = np.empty((times.size, J, 3))
    for k, (b, p) in enumerate(zip(bar, pos)):
        m = moves[b]
        joints[k] = rest + direction[m] * np.sin(2 * np.pi * (p - b) + phase[m])[:, None] + offset[b]
    return sm.DanceJoints(times, joints)


def _aaba(section: int = 16):
    """Bar identities of an AABA song: the A sections the same music bar for bar."""
    a = list(range(section))
    return np.array(a + a + list(range(100, 100 + section)) + a)


def _aaab(section: int = 8):
    """Bar identities of an AAAB song (its exact repeats are more than 5 % of the block pairs)."""
    a = list(range(section))
    return np.array(a + a + a + list(range(100, 100 + section)))


def _row(moves, identity, **kw):
    n = len(identity)
    grid = _grid(n)
    sd = sm.song_dance("test", _dance(moves, grid, n, **kw), grid, _music(identity), n * 240.0 / BPM)
    assert sd.bars.size == n
    return sm.structure_row(sd)


def test_a_dance_repeating_with_the_music_scores_auc_one_and_its_strongest_repeat_lowest():
    identity = _aaab()
    row = _row(identity, identity, wander=3.0)     # the same moves wherever the music repeats, anywhere on stage
    assert row["repeat_auc"] == pytest.approx(1.0)
    assert row["strongest_repeat_percentile"] == pytest.approx(0.0)
    i, j = row["strongest_repeat_bars"]
    assert np.all(identity[i:i + 4] == identity[j:j + 4]) and j - i >= 8
    assert row["repeat_pairs"] == round(0.05 * row["block_pairs"])
    # AABA: the 5 % most similar pairs are the exact repeats and blocks overlapping them in part (danced alike
    # in part): still well above no link
    identity = _aaba()
    assert _row(identity, identity)["repeat_auc"] > 0.8


def test_a_dance_unrelated_to_the_music_scores_auc_about_a_half():
    identity = _aaba()
    aucs = [_row(np.random.default_rng(s).permutation(identity.size), identity, seed=s)["repeat_auc"]
            for s in range(6)]                     # every bar a move of its own
    assert abs(np.mean(aucs) - 0.5) < 0.08 and max(abs(a - 0.5) for a in aucs) < 0.2
    # the moves of the A sections shifted by a bar against the music: repeated, but not where the music is
    shifted = np.roll(identity, 8)
    assert _row(shifted, identity)["repeat_auc"] < 0.75


def test_auc_counts_ties_half_and_matches_all_pairs():
    assert sm.auc([0, 1], [2, 3]) == 1.0 and sm.auc([2, 3], [0, 1]) == 0.0
    assert sm.auc([1, 1], [1, 1]) == 0.5
    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 5, 30), rng.integers(0, 7, 40)
    brute = np.mean((x[:, None] < y[None]) + 0.5 * (x[:, None] == y[None]))
    assert sm.auc(x, y) == pytest.approx(brute)


def test_bar_distance_ignores_where_on_stage_but_not_height():
    grid = _grid(4)
    d = _dance([0, 0, 1, 1], grid, 4)
    w = sm.bar_windows(d, grid, np.arange(4))
    assert w.shape == (4, sm.SAMPLES_PER_BAR, J, 3)
    moved = w.copy()
    moved[..., 0] += 7.0
    moved[..., 2] -= 3.0
    assert sm.bar_distances(w, sm.metrics.center_windows(moved, sm._ROOT)).diagonal() == pytest.approx(0, abs=1e-9)
    raised = w.copy()
    raised[..., 1] += 0.3
    assert sm.bar_distances(w, raised).diagonal() == pytest.approx(0.3)
    dist = sm.bar_distances(w)
    assert dist[0, 1] == pytest.approx(0, abs=1e-9) and dist[0, 2] > 0.5


def test_twins_on_identical_partly_shared_and_different_dances():
    grid = _grid(8)
    a = sm.bar_windows(_dance(np.arange(8), grid, 8), grid, np.arange(8))
    b = sm.bar_windows(_dance([0, 1, 2, 3, 20, 21, 22, 23], grid, 8), grid, np.arange(8))
    assert sm.twin_share(a, a) == 1.0
    assert sm.twin_share(a, b) == 0.5 and sm.twin_share(b, a) == 0.5
    assert sm.twin_share(a, a + np.array([0.0, 0.06, 0.0])) == 0.0      # 0.06 u higher: no twin
    assert sm.twin_share(a, a + np.array([0.0, 0.04, 0.0])) == 1.0


def test_shared_pairs_count_every_occurrence_and_baseline_rows():
    assert sm.shared_pair_share([1, 2, 3, 1, 2], [5, 1, 2, 9]) == pytest.approx(2 / 4)
    assert sm.shared_pair_share([1, 2, 3], [3, 2, 1]) == 0.0
    a = np.array([[0, 5], [0, 6], [1, 2]])
    b = np.array([[1, 2], [0, 5], [0, 6]])
    assert sm.shared_pair_share(a, b) == 0.5                # ([0,5],[0,6]) yes, ([0,6],[1,2]) no


def test_bar_speed_is_the_upper_body_speed_of_each_bar_and_spearman_follows_it():
    n = 6
    grid = _grid(n)
    times = np.arange(n * 60 + 1) / 30.0
    speed = np.array([1.0, 4.0, 2.0, 8.0, 0.5, 3.0])            # units / s per bar
    x = np.concatenate([[0.0], np.cumsum(np.repeat(speed, 60) / 30.0)])
    joints = np.zeros((times.size, J, 3))
    joints[:, sm._UPPER, 0] = x[:, None]                        # the upper body slides, the centre stays
    got = sm.bar_speeds(sm.DanceJoints(times, joints), grid, np.arange(n))
    assert got == pytest.approx(speed)
    music = _music(np.arange(n))
    music = BarMusic(**{**music.__dict__, "loudness": 2 * speed - 30})
    assert sm.loudness_speed(music, got) == pytest.approx(1.0)
    assert sm.spearman(speed, -speed) == pytest.approx(-1.0)
    from scipy.stats import spearmanr

    rng = np.random.default_rng(1)
    a, b = rng.integers(0, 6, 40), rng.normal(size=40)
    assert sm.spearman(a, b) == pytest.approx(spearmanr(a, b)[0])
    assert np.isnan(sm.spearman([1, 1, 1, 1], [1, 2, 3, 4]))


def test_interpolated_joints_between_frames_and_whole_bars():
    d = sm.DanceJoints(np.array([0.0, 1.0, 2.0]), np.arange(3, dtype=float)[:, None, None] * np.ones((3, 2, 3)))
    assert d.at([0.25, 1.5, 5.0])[:, 0, 0] == pytest.approx([0.25, 1.5, 2.0])
    grid = _grid(10)                                            # bars of 2 s from 0
    assert sm.whole_bars(grid, 0.0, 9.0).tolist() == [0, 1, 2, 3]
    assert sm.whole_bars(grid, 1.0, 8.0).tolist() == [1, 2, 3]


def test_path_advantages_over_the_other_allowed_vocabularies():
    emission = np.array([[0.0, 3.0, 1.0, -50.0], [2.0, 0.0, 0.0, -50.0], [0.0, 0.0, 6.0, -50.0]])
    log_t = np.log(np.full((4, 4), 0.1))
    log_t[1, 0] = np.log(0.6)
    log_t[0, 2] = np.log(0.2)
    allowed = np.array([True, True, True, False])               # vocabulary 3 is never generated
    e, t = sm.path_advantages([1, 0, 2], emission, log_t, allowed)
    assert e == pytest.approx(np.mean([3.0 - 0.5, 2.0 - 0.0, 6.0 - 0.0]))
    assert t == pytest.approx(np.mean([np.log(0.6) - np.log(0.1), np.log(0.2) - np.log(0.1)]))


def test_the_real_wavefile_dance_repeats_its_song(shared_data):
    """The hand-made dance on its own song dances the song's strongest repeat alike (issue 20: 3.8 %)."""
    from pathlib import Path

    from machinedancing.core import manifest as manifest_mod
    from machinedancing.core.model.training_data import dance_windows
    from machinedancing.core.music import audio
    from machinedancing.core.evaluation import music_replacement as mr

    root = Path(__file__).resolve().parents[3]
    spec = next(d for d in manifest_mod.load_training_set(root / "training" / "manifest.toml").dances
                if d.name == "wavefile")
    dw = dance_windows(spec)
    y, _ = audio.load_audio(spec.audio)
    music = mr.song_music("wavefile_short", y, dw.grid)
    frames = np.arange(dw.offset_frames, dw.last_frame + 1)
    times = (frames - dw.offset_frames) / 30.0
    times = times[times <= music.duration]
    sd = sm.song_dance("real", sm.DanceJoints.from_pose(dw.pose_at(times), times), dw.grid, music.bar_music,
                       music.duration)
    row = sm.structure_row(sd)
    assert 45 <= row["bars"] <= 50
    assert row["strongest_repeat_percentile"] < 10.0
    assert row["repeat_auc"] > 0.55


def test_repeats_found_in_audio_whose_a_passages_are_identical():
    """From samples: an AABA song whose A passages are the same audio; a dance repeating at the As scores
    AUC 1 and its strongest repeat lowest, one that ignores them does not."""
    from machinedancing.core.music import audio, synth

    section = 8
    y, sr, grid = synth.synthesize_song(bpm=BPM, bars=4 * section, sections=[(0, section), (1, section),
                                                                                 (2, section), (0, section)], seed=4)
    start = np.round(grid.position_to_time(np.arange(4 * section + 1, dtype=float)) * sr).astype(int)
    a = y[start[0]:start[section]]
    for k in (1, 3):                                              # the As: bars 0-7 again
        y[start[k * section]:start[(k + 1) * section]] = a
    duration = len(y) / sr
    bars = sm.whole_bars(grid, 0.0, duration)
    music = sm.bar_music_of(y, sr, grid, bars)
    identity = np.array(list(range(section)) * 2 + list(range(100, 100 + section)) + list(range(section)))
    n = bars.size

    def row(moves):
        d = _dance(moves, grid, n, duration=duration)
        sd = sm.song_dance("aaba", d, grid, music, duration)
        assert sd.bars.size == n
        return sm.structure_row(sd)
    repeating = row(identity[:n])
    # among the exact repeats (about 5 % of the pairs), which differ by the interpolation between frames only
    assert repeating["repeat_auc"] > 0.95 and repeating["strongest_repeat_percentile"] < 4.0
    i, j = repeating["strongest_repeat_bars"]
    assert (j - i) % section == 0 and np.all(identity[i:i + 4] == identity[j:j + 4])
    assert row(np.arange(n))["repeat_auc"] < 0.8
