# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat grid → the paper's 1.5-bar windows on normalised time, sampled on one shared grid.

The window of bar n covers bar positions [n - 0.5, n + 1.0): from beat 3 of the
previous bar to the end of beat 4 of bar n.  Normalised time t = position - n,
so one bar is 1.0 whatever the tempo, and tempo may change from bar to bar
(time ↔ position is piecewise linear through the beats, :class:`beats.BeatGrid`).

Every window, of poses and of audio features alike, is sampled at the same
S = 48 normalised times :data:`GRID_T`: the centres of cells 1/32 bar wide.
1/32 bar = 1/8 beat, about 55 ms at 136 BPM (1.65 VMD frames): finer than
MMD keyframes are usually spaced and than the 23 ms audio frames need to be
resolved for dance, while S³ stays tiny for the GP.  Consecutive windows
overlap by half a bar, 16 cells: beats 3-4 of bar n are cells 32..47 of window n
and cells 0..15 of window n + 1 (:data:`OVERLAP_PREV`, :data:`OVERLAP_NEXT`).

Audio features are *cell averages*: the mean over each cell's time span of the
feature frames linearly interpolated between their centres (an exact integral,
not a sum of whichever frames happen to fall in the cell).  That is a box
anti-aliasing filter one cell wide, continuous in the grid, and it behaves the
same whether a cell holds 1 or 5 frames (slow or fast songs).  Poses are
sampled at the cell centres (``window_vmd_frames``): VMD curves are smooth between
keys and can be evaluated anywhere.
"""
from __future__ import annotations

import numpy as np

from ..music.beats import BeatGrid

WINDOW_START = -0.5
WINDOW_END = 1.0
#: Cells per bar of the shared grid.
CELLS_PER_BAR = 32
#: Number of grid samples per window.
S = int(round((WINDOW_END - WINDOW_START) * CELLS_PER_BAR))
#: (S,) normalised times of the shared window grid: cell centres, -0.5 + (s + 0.5) / 32.
GRID_T = WINDOW_START + (np.arange(S) + 0.5) / CELLS_PER_BAR
#: (S + 1,) normalised cell edges.
GRID_EDGES = WINDOW_START + np.arange(S + 1) / CELLS_PER_BAR
#: Cells shared by consecutive windows: cells OVERLAP_PREV of window n = cells OVERLAP_NEXT of n + 1.
OVERLAP_PREV = slice(S - CELLS_PER_BAR // 2, S)
OVERLAP_NEXT = slice(0, CELLS_PER_BAR // 2)


def window_times(grid: BeatGrid, bars, t=GRID_T) -> np.ndarray:
    """Times in seconds of normalised times ``t (S,)`` in the windows of ``bars (N,)``.

    Returns:
        (N, S) seconds.
    """
    bars = np.asarray(bars, dtype=float).reshape(-1)
    return grid.position_to_time(bars[:, None] + np.asarray(t, dtype=float)[None, :])


def bar_durations(grid: BeatGrid, bars) -> np.ndarray:
    """(N,) seconds from the start of each of ``bars (N,)`` to the next bar line on ``grid``."""
    bars = np.asarray(bars, dtype=float).reshape(-1)
    return np.asarray(grid.position_to_time(bars + 1.0) - grid.position_to_time(bars), dtype=float)


def window_vmd_frames(grid: BeatGrid, bars, *, fps: float = 30.0, offset_frames: float = 0.0,
                  t=GRID_T) -> np.ndarray:
    """(N, S) fractional VMD frames of the grid samples: ``offset_frames + fps * window_times``.

    ``offset_frames`` is the VMD frame at which the grid's time 0 plays (a song's
    ``audio_offset_frames``; 0 for grids made in the dance's own frames).
    """
    return offset_frames + fps * window_times(grid, bars, t)


def full_window_bars(grid: BeatGrid, start: float, end: float, *, within_beats: bool = True) -> np.ndarray:
    """Bars whose whole window [n - 0.5, n + 1) lies within the time span [start, end] s.

    Args:
        grid: the beat grid.
        start, end: the span with data (e.g. 0 and the song's duration).
        within_beats: also require the window to lie within the grid's first..last
            beat (no extrapolated tempo).

    Returns:
        (N,) int bar numbers, increasing.
    """
    p0 = float(grid.time_to_position(start))
    p1 = float(grid.time_to_position(end))
    if within_beats:
        p0 = max(p0, float(grid.positions[0]))
        p1 = min(p1, float(grid.positions[-1]))
    eps = 1e-9
    first = int(np.ceil(p0 - WINDOW_START - eps))
    last = int(np.floor(p1 - WINDOW_END + eps))
    return np.arange(first, last + 1) if last >= first else np.zeros(0, dtype=int)


def _cumulative_integral(values: np.ndarray, period: float) -> np.ndarray:
    """(F, d) integral from frame 0 to each frame of the piecewise-linear signal (trapezoids)."""
    c = np.zeros_like(values, dtype=float)
    c[1:] = np.cumsum(0.5 * period * (values[1:] + values[:-1]), axis=0)
    return c


def _integral_at(values: np.ndarray, cum: np.ndarray, period: float, x: np.ndarray) -> np.ndarray:
    """Integral of the piecewise-linear signal from frame 0 to frame coordinates ``x`` (...,), edge-held.

    Returns (..., d).  Beyond the ends the signal is held at the edge values.
    """
    F = len(values)
    xc = np.clip(x, 0.0, F - 1.0)
    i = np.minimum(np.floor(xc).astype(int), F - 2)
    u = (xc - i)[..., None]
    f0 = values[i]
    f1 = values[i + 1]
    inside = cum[i] + period * (u * f0 + 0.5 * u * u * (f1 - f0))
    below = np.minimum(x, 0.0)[..., None] * period * values[0]
    above = np.maximum(x - (F - 1.0), 0.0)[..., None] * period * values[-1]
    return inside + below + above


def cell_averages(frame_values: np.ndarray, frame_times: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of linearly interpolated frames over each cell.

    Args:
        frame_values: (F, d) values at evenly spaced ``frame_times (F,)`` seconds (F ≥ 2).
        edges: (..., S + 1) cell edge times in seconds, increasing along the last axis.

    Returns:
        (..., S, d) float64 cell means (edge frames held beyond the ends).
    """
    values = np.asarray(frame_values, dtype=float)
    times = np.asarray(frame_times, dtype=float)
    if len(values) < 2:
        raise ValueError("need at least two feature frames")
    period = float(times[1] - times[0])
    cum = _cumulative_integral(values, period)
    x = (np.asarray(edges, dtype=float) - times[0]) / period
    integral = _integral_at(values, cum, period, x)
    widths = np.diff(np.asarray(edges, dtype=float), axis=-1)[..., None]
    return np.diff(integral, axis=-2) / widths


def feature_windows(features, grid: BeatGrid, bars) -> np.ndarray:
    """Audio feature windows: cell averages over the shared grid.

    Args:
        features: :class:`audio.FeatureFrames` (values (F, 32), times (F,)).
        grid: the song's beat grid.
        bars: (N,) bar numbers (usually :func:`full_window_bars`).

    Returns:
        (N, S, 32) float64.
    """
    edges = window_times(grid, bars, GRID_EDGES)
    return cell_averages(features.values, features.times, edges)
