# SPDX-License-Identifier: GPL-3.0-or-later
"""A user's corrections of a beat grid: halve / double the tempo, shift the bar starts, move the beats by half a beat."""
import numpy as np
import pytest

from machinedancing.core.music import beat_edits
from machinedancing.core.music.beats import BeatGrid
from machinedancing.core.errors import BeatGridError


def grid(bars=4, bpm=120.0, start=0.5, lead=0):
    """Bars of four beats from ``start`` s; ``lead`` pickup beats before the first bar start."""
    k = np.arange(-lead, 4 * bars + 1)
    return BeatGrid(start + k * 60.0 / bpm, k / 4.0)


def test_halve_keeps_beats_1_and_3_and_two_bars_make_one():
    g = grid(bars=4)
    h = beat_edits.halve_tempo(g)
    np.testing.assert_array_equal(h.times, g.times[::2])
    np.testing.assert_allclose(h.positions, np.arange(9) / 4)
    assert h.tempo_bpm() == pytest.approx(60.0) and h.num_bars == 2
    np.testing.assert_allclose(h.bar_starts(), g.bar_starts()[::2])


def test_double_puts_a_beat_half_way_and_every_bar_becomes_two():
    g = grid(bars=3, bpm=100.0)
    d = beat_edits.double_tempo(g)
    assert d.num_beats == 2 * g.num_beats - 1 and d.num_bars == 6
    np.testing.assert_allclose(d.times[::2], g.times)
    np.testing.assert_allclose(d.times[1::2], 0.5 * (g.times[:-1] + g.times[1:]))
    assert d.tempo_bpm() == pytest.approx(200.0)


def test_halving_a_doubled_grid_gives_it_back_and_keeps_uneven_beats():
    g = grid(bars=4, lead=2)
    times = g.times.copy()
    times[5] += 0.03                                       # a hand-placed beat keeps its time
    g = BeatGrid(times, g.positions)
    back = beat_edits.halve_tempo(beat_edits.double_tempo(g))
    np.testing.assert_array_equal(back.times, g.times)
    np.testing.assert_allclose(back.positions, g.positions)


def test_shift_bars_later_and_earlier():
    g = grid(bars=4)
    later = beat_edits.shift_bars(g, 1)
    np.testing.assert_array_equal(later.times, g.times)
    np.testing.assert_allclose(later.bar_starts(), g.bar_starts()[:-1] + 0.5)
    earlier = beat_edits.shift_bars(g, -1)
    np.testing.assert_allclose(earlier.bar_starts(), np.concatenate([g.bar_starts()[1:] - 0.5, [g.times[-1]]])[:4])
    back = beat_edits.shift_bars(later, -1)
    np.testing.assert_allclose(back.positions, g.positions)
    two = beat_edits.shift_bars(g, 2)
    np.testing.assert_allclose(two.bar_starts(), g.bar_starts()[:-1] + 1.0)


def test_shift_bars_from_a_time_changes_only_the_bars_after_it():
    g = grid(bars=6)                                       # bar starts at 0.5, 2.5, 4.5, ...
    s = beat_edits.shift_bars(g, 1, from_time=4.4)
    starts = s.bar_starts()
    np.testing.assert_allclose(starts[:2], [0.5, 2.5])
    np.testing.assert_allclose(starts[2:], g.bar_starts()[2:-1] + 0.5)
    assert np.diff(starts)[1] == pytest.approx(2.5)        # the bar where the shift begins has five beats
    e = beat_edits.shift_bars(g, -1, from_time=4.4)
    assert np.diff(e.bar_starts())[1] == pytest.approx(1.5)


def test_half_a_beat_later_from_a_time_and_back():
    g = grid(bars=6)                                       # a beat every 0.5 s from 0.5 s
    later = beat_edits.shift_half_beat(g, 1, from_time=4.4)
    moved = g.times >= 4.4
    np.testing.assert_allclose(later.times[~moved[:len(later.times)]], g.times[~moved])
    np.testing.assert_allclose(later.times[moved], g.times[moved] + 0.25)
    np.testing.assert_allclose(later.positions, g.positions)         # every beat keeps its place in the bars
    np.testing.assert_array_equal(later.is_bar_start(), g.is_bar_start())
    assert np.diff(later.times)[np.argmax(moved) - 1] == pytest.approx(0.75)   # the interval where it begins
    back = beat_edits.shift_half_beat(later, -1, from_time=4.4)
    np.testing.assert_allclose(back.times, g.times, atol=1e-12)
    np.testing.assert_allclose(back.positions, g.positions)
    everything = beat_edits.shift_half_beat(g, -1)
    np.testing.assert_allclose(everything.times, g.times - 0.25)


def test_half_a_beat_twice_makes_a_bar_of_five_or_three_beats():
    g = grid(bars=6)
    later = beat_edits.shift_half_beat(beat_edits.shift_half_beat(g, 1, from_time=4.4), 1, from_time=4.4)
    assert later.num_beats == g.num_beats + 1                          # a beat half-way across the gap
    np.testing.assert_allclose(np.diff(later.times), 0.5)
    assert np.diff(np.flatnonzero(later.is_bar_start())).tolist() == [4, 5, 4, 4, 4, 4]
    earlier = beat_edits.shift_half_beat(beat_edits.shift_half_beat(g, -1, from_time=4.4), -1, from_time=4.1)
    assert earlier.num_beats == g.num_beats - 1                        # the beat overrun is dropped
    np.testing.assert_allclose(np.diff(earlier.times), 0.5)
    assert np.diff(np.flatnonzero(earlier.is_bar_start())).tolist() == [4, 3, 4, 4, 4, 4]


@pytest.mark.parametrize("call,needle", [
    (lambda g: beat_edits.shift_half_beat(g, 2), "half a beat"),
    (lambda g: beat_edits.shift_half_beat(g, 1, from_time=99.0), "no beat at or after 99"),
    (lambda g: beat_edits.shift_bars(g, 0), "other than 0"),
    (lambda g: beat_edits.shift_bars(g, 1, from_time=99.0), "no beat at or after 99"),
    (lambda g: beat_edits.halve_tempo(BeatGrid(g.times[:9], g.positions[:9])), "cannot halve"),
])
def test_impossible_corrections_say_why(call, needle):
    with pytest.raises(BeatGridError, match=needle) as info:
        call(grid(bars=4))
    assert "\n" not in str(info.value)
