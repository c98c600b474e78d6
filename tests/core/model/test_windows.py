# SPDX-License-Identifier: GPL-3.0-or-later
"""1.5-bar windows on a beat grid whose tempo changes bar to bar."""
import numpy as np
import pytest

from machinedancing.core.model import windows
from machinedancing.core.music.audio import FeatureFrames
from machinedancing.core.music.beats import BeatGrid

BAR_LENGTHS = np.array([2.0, 1.6, 2.4, 1.2, 2.0, 1.8])
START = 0.7


def changing_grid():
    starts = np.concatenate([[START], START + np.cumsum(BAR_LENGTHS)])
    times = np.concatenate([s + np.arange(4) * L / 4 for s, L in zip(starts[:-1], BAR_LENGTHS)] + [starts[-1:]])
    flags = np.zeros(len(times), dtype=bool)
    flags[::4] = True
    return BeatGrid.from_beats(times, flags), starts


def test_grid_constants():
    assert windows.S == 48 and windows.GRID_T.shape == (48,)
    np.testing.assert_allclose(windows.GRID_T, -0.5 + (np.arange(48) + 0.5) / 32)
    assert windows.GRID_EDGES[0] == -0.5 and windows.GRID_EDGES[-1] == 1.0
    # the overlap of consecutive windows is the same normalised span, one bar apart
    np.testing.assert_allclose(windows.GRID_T[windows.OVERLAP_PREV] - 1.0, windows.GRID_T[windows.OVERLAP_NEXT])


def test_window_cuts_follow_each_bars_tempo():
    grid, starts = changing_grid()
    bars = np.arange(1, 6)
    edges = windows.window_times(grid, bars, windows.GRID_EDGES)
    for row, n in zip(edges, bars):
        # starts at beat 3 of the previous bar, ends at the end of beat 4 of bar n
        assert row[0] == pytest.approx(starts[n - 1] + 0.5 * BAR_LENGTHS[n - 1])
        assert row[16] == pytest.approx(starts[n])
        assert row[-1] == pytest.approx(starts[n + 1])
        # inside each bar the cells are evenly spaced at that bar's tempo
        np.testing.assert_allclose(np.diff(row[:17]), BAR_LENGTHS[n - 1] / 32)
        np.testing.assert_allclose(np.diff(row[16:]), BAR_LENGTHS[n] / 32)
    centres = windows.window_times(grid, bars)
    np.testing.assert_allclose(centres, 0.5 * (edges[:, 1:] + edges[:, :-1]))
    # and mapped back, every sample's normalised time is exactly GRID_T
    np.testing.assert_allclose(grid.time_to_position(centres) - bars[:, None], np.tile(windows.GRID_T, (5, 1)),
                               atol=1e-12)


def test_window_vmd_frames_offset_and_fps():
    grid, _ = changing_grid()
    f = windows.window_vmd_frames(grid, [2], fps=30.0, offset_frames=155.0)
    np.testing.assert_allclose(f, 155.0 + 30.0 * windows.window_times(grid, [2]))


def test_full_window_bars():
    grid, starts = changing_grid()
    # within the beats: bar 0's window starts half a bar before the first beat, so bars 1..5
    np.testing.assert_array_equal(windows.full_window_bars(grid, 0.0, 100.0), np.arange(1, 6))
    # without that limit the extrapolated tempo allows bar 0 when data start a second earlier
    np.testing.assert_array_equal(windows.full_window_bars(grid, -1.0, starts[-1], within_beats=False),
                                  np.arange(0, 6))
    np.testing.assert_array_equal(windows.full_window_bars(grid, 0.0, starts[-1], within_beats=False),
                                  np.arange(1, 6))
    np.testing.assert_array_equal(windows.full_window_bars(grid, -1.0, starts[-1] + BAR_LENGTHS[-1], within_beats=False),
                                  np.arange(0, 7))
    # a span ending exactly at the end of bar 3 still holds window 3, not 4
    np.testing.assert_array_equal(windows.full_window_bars(grid, starts[1], starts[4]), np.arange(2, 4))
    assert len(windows.full_window_bars(grid, starts[2], starts[3])) == 0


def linear_features(times, slopes, offsets):
    return FeatureFrames(values=(offsets[None, :] + times[:, None] * slopes[None, :]).astype(np.float32),
                         times=times)


def test_feature_windows_of_a_linear_signal_are_its_cell_centre_values():
    """The cell mean of a linear function is its value at the cell centre, whatever the tempo."""
    grid, _ = changing_grid()
    frames = np.arange(0, 15.0, 512 / 22050)
    slopes = np.linspace(-1, 1, 32)
    feats = linear_features(frames, slopes, np.linspace(0, 3, 32))
    bars = np.arange(1, 6)
    w = windows.feature_windows(feats, grid, bars)
    assert w.shape == (5, 48, 32)
    expected = feats.values[0] + windows.window_times(grid, bars)[..., None] * slopes
    np.testing.assert_allclose(w, expected, atol=1e-4)


def test_feature_windows_average_over_the_cell():
    """A click train alternating every frame averages out in cells several frames wide."""
    grid = BeatGrid.from_bpm(60.0, 0.0, 20.0)  # slow: a cell is 125 ms, about 5.4 frames
    period = 512 / 22050
    t = np.arange(0, 20.0, period)
    values = np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0)[:, None] * np.ones((1, 32))
    feats = FeatureFrames(values=values.astype(np.float32), times=t)
    w = windows.feature_windows(feats, grid, [2, 3])
    # a point sample would be ±1; the exact cell mean of the interpolated zig-zag is tiny
    assert np.abs(w).max() < period / 0.125 + 1e-9
    # in a fast song (cell shorter than a frame) the cell mean equals linear interpolation
    fast = BeatGrid.from_bpm(240.0, 0.0, 20.0)  # a cell is 7.8 ms
    ramp = linear_features(t, np.ones(32), np.zeros(32))
    wf = windows.feature_windows(ramp, fast, [4])
    np.testing.assert_allclose(wf[0, :, 0], windows.window_times(fast, [4])[0], atol=1e-5)


def test_feature_windows_hold_edge_values_outside_the_frames():
    grid = BeatGrid.from_bpm(120.0, 0.0, 10.0)
    t = np.arange(0, 1.0, 512 / 22050)
    feats = FeatureFrames(values=np.ones((len(t), 32), np.float32) * 2.0, times=t)
    w = windows.feature_windows(feats, grid, [3])
    np.testing.assert_allclose(w, 2.0)
