# SPDX-License-Identifier: GPL-3.0-or-later
"""music_replacement: the replaced-music probe's replacements, its figures, and its listeners."""
import numpy as np
import pytest

from machinedancing.core.evaluation import music_replacement as mr
from machinedancing.core.music import audio, beats

import choreography

SR = audio.SAMPLE_RATE


def _stepped_song(name, bpm, n_bars, values, lead_in=0.3):
    """Samples whose bar k is the constant ``values[k]`` (0 outside the bars), on a grid of ``bpm``."""
    bar = 240.0 / bpm
    duration = lead_in + n_bars * bar + 0.4
    grid = beats.BeatGrid.from_bpm(bpm, lead_in, duration)
    y = np.zeros(int(round(duration * SR)), dtype=np.float32)
    for k in range(n_bars):
        y[int(round((lead_in + k * bar) * SR)):int(round((lead_in + (k + 1) * bar) * SR))] = values[k]
    return mr.song_music(name, y, grid, duration=duration)


def _bar_values(song, n_bars, lead_in=0.3, bpm=120.0):
    """The sample value in the middle of each bar."""
    bar = 240.0 / bpm
    return np.array([song.samples[int(round((lead_in + (k + 0.5) * bar) * SR))] for k in range(n_bars)])


def test_replacements_keep_the_grid_and_move_the_bars():
    values = np.arange(1, 9) / 10.0
    song = _stepped_song("a", 120.0, 8, values)
    other = _stepped_song("b", 100.0, 5, 0.05 + np.arange(5) / 10.0)
    got = mr.replacements(song, other, seed=3)
    assert list(got) == list(mr.REPLACEMENTS)
    for music in got.values():
        assert music.grid is song.grid and music.duration == song.duration
        assert len(music.bar_music) == len(song.bar_music)
    assert np.array_equal(got["reversed"].samples, song.samples[::-1])
    shuffled = _bar_values(got["bars shuffled"], 8)
    assert sorted(shuffled.tolist()) == pytest.approx(values.tolist()) and not np.allclose(shuffled, values)
    # the other song's bar k (cycling over its 5 bars) lands on this song's bar k
    assert _bar_values(got["another song"], 8) == pytest.approx((0.05 + np.arange(8) % 5 / 10.0).tolist())
    assert got["another song"].samples.size == song.samples.size
    constant = got["constant"]
    assert constant.samples is None
    v = constant.features.values
    assert np.all(v == v[0]) and np.all(v[:, 16:] == 0) and v.shape == song.features.values.shape
    for field in ("chroma", "mfcc", "loudness", "flux", "onsets", "accents"):
        x = getattr(constant.bar_music, field)
        assert np.allclose(x, x[0])
    assert np.array_equal(constant.bar_music.coverage, song.bar_music.coverage)


def test_pairs_kept_and_bars_changed():
    kept, changed = mr.kept_and_changed([1, 2, 3, 4, 5], [9, 1, 2, 3, 4])     # the same loop a bar late
    assert kept == pytest.approx(3 / 4) and changed == 1.0
    assert mr.kept_and_changed([1, 2, 3], [1, 2, 3]) == (1.0, 0.0)
    rows = np.array([[0, 1], [0, 2], [1, 7]])
    kept, changed = mr.kept_and_changed(rows, np.array([[0, 1], [0, 2], [1, 8]]))
    assert kept == 0.5 and changed == pytest.approx(1 / 3)
    with pytest.raises(ValueError):
        mr.kept_and_changed([1, 2], [1, 2, 3])


def test_a_method_that_does_not_listen_keeps_everything():
    song = _stepped_song("a", 120.0, 8, np.linspace(0.1, 0.8, 8))
    fixed = np.array([3, 1, 4, 1, 5, 9, 2, 6, 5, 3])
    out = mr.probe(lambda music: fixed, song, None)
    assert set(out) == {"reversed", "bars shuffled", "constant"}
    assert all(r == {"pairs_kept": 1.0, "bars_changed": 0.0} for r in out.values())


def test_the_model_and_retrieval_listen_to_a_synthesised_song():
    from machinedancing.core.evaluation.baselines import SourceDance
    from machinedancing.core.model.generation import song_bars

    model = choreography.trained()[0]
    arr = choreography.arrangement(12, seed=5)
    y, sr, grid = choreography.song(arr, 126.0, seed=5)
    song = mr.song_music("synth", y, grid)
    other_arr = choreography.arrangement(12, seed=6)
    oy, _, ogrid = choreography.song(other_arr, 110.0, seed=6)
    other = mr.song_music("other", oy, ogrid)
    n = song_bars(grid, song.duration).size

    listen = mr.model_listener(model)
    path = listen(song)
    assert path.shape == (n,)
    assert listen(mr.replacements(song, None)["constant"]).shape == (n,)
    out = mr.probe(listen, song, other, original=path)
    assert set(out) == set(mr.REPLACEMENTS)
    for r in out.values():
        assert 0.0 <= r["pairs_kept"] <= 1.0 and 0.0 <= r["bars_changed"] <= 1.0
    # an option Model.generate lacks: the constant replacement says so instead of dropping it
    fussy = mr.probe(lambda m: (_ for _ in ()).throw(ValueError("no")) if m.samples is None else path,
                     song, None, original=path)
    assert np.isnan(fussy["constant"]["pairs_kept"]) and fussy["constant"]["note"] == "no"

    dances, _ = choreography.training_dances()
    sources = [SourceDance(d.name, None, d.bars, None, d.music_windows) for d in dances]
    retrieve = mr.retrieval_listener(sources)
    choices = retrieve(song)
    assert choices.shape == (n, 2)
    flat = retrieve(mr.replacements(song, None)["constant"])
    inner = flat[1:-2]                                   # bars whose windows lie wholly inside the song
    assert np.all(inner == inner[0])                     # constant music: the same window everywhere
