# SPDX-License-Identifier: GPL-3.0-or-later
"""Bar phase held by the song's repetitions: music that repeats keeps its bar position.

The beat-to-beat decoding of :mod:`.beat_tracking` may change the bar phase (a
bar of two or three beats, a half-beat skip) wherever the bar cues of one
passage outweigh the cost of the change.  A real odd bar shows in the song's
structure: material from before it that comes back after it comes back a
number of beats later that is not a multiple of the bar.  So a decoded path
with phase changes is checked against the repetitions of the song:

* **Repeated windows** (:func:`repeated_windows`): the beats' mean timbre
  (``SongFeatures.timbre`` over each beat, each dimension standardised over the
  song, rows normalised) gives a cosine self-similarity of beats; a window of
  :data:`WINDOW_BEATS` beats (four bars) starting at beat i *repeats* at lag L
  (at least :data:`MIN_LAG_BEATS`) when the mean similarity of beats i + k and
  i + k + L over the window is at least :data:`REPEAT_SIMILARITY`; for each i
  the best such lag is kept.
* **Agreement** (:func:`bar_agreement`): the fraction of the beat pairs of the
  repeated windows (weighted by the window's similarity) to which a path gives
  the same bar position, each pair's times mapped to the path's nearest beats.

:func:`prefer_repeating` keeps the decoded path unless at least
:data:`MIN_WINDOWS` windows repeat and the path without phase changes agrees
with them by :data:`AGREEMENT_MARGIN` more (a song whose repeated material
falls on whole bars of one grid has no odd bar; one with a real 2/4 bar repeats
across it at a lag of 2 mod 4 beats and keeps its decoded bars).
"""
from __future__ import annotations

import numpy as np

WINDOW_BEATS = 16
MIN_LAG_BEATS = 8
REPEAT_SIMILARITY = 0.6
MIN_WINDOWS = 8
AGREEMENT_MARGIN = 0.1


def beat_means(x: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B, d) mean of ``x (F, d)`` over each beat [frames[i], frames[i + 1]) (the last beat: as long as the one
    before it); ``frames (B,)`` increasing ints."""
    frames = np.clip(np.asarray(frames, dtype=int), 0, len(x))
    last = frames[-1] + (frames[-1] - frames[-2] if len(frames) > 1 else 1)
    edges = np.r_[frames, min(len(x), last)]
    c = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    return (c[edges[1:]] - c[edges[:-1]]) / np.maximum(edges[1:] - edges[:-1], 1)[:, None]


def repeated_windows(beat_features: np.ndarray, *, window: int = WINDOW_BEATS, min_lag: int = MIN_LAG_BEATS,
                     threshold: float = REPEAT_SIMILARITY) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Windows of beats that repeat later in the song (see the module doc).

    Args:
        beat_features: (B, d) one row per beat.

    Returns:
        starts (N,) first beat of each repeated window, lags (N,) beats to its best repeat,
        similarity (N,) the window's mean cosine similarity with it.
    """
    x = np.asarray(beat_features, dtype=float)
    n = len(x)
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    if n < window + min_lag:
        return empty
    x = (x - x.mean(axis=0)) / (x.std(axis=0) + 1e-9)
    x /= np.linalg.norm(x, axis=1, keepdims=True) + 1e-12
    sim = x @ x.T
    best = np.full(n, -np.inf)
    best_lag = np.zeros(n, dtype=int)
    for lag in range(min_lag, n - window + 1):
        c = np.concatenate([[0.0], np.cumsum(np.diagonal(sim, lag))])
        run = (c[window:] - c[:-window]) / window                  # (n - lag - window + 1,)
        better = run > best[:len(run)]
        best[:len(run)][better] = run[better]
        best_lag[:len(run)][better] = lag
    starts = np.flatnonzero(best >= threshold)
    if len(starts) == 0:
        return empty
    return starts, best_lag[starts], best[starts]


def bar_agreement(times: np.ndarray, positions: np.ndarray, beat_times: np.ndarray, starts: np.ndarray,
                  lags: np.ndarray, weights: np.ndarray, window: int = WINDOW_BEATS) -> float:
    """Weighted fraction of the repeated beat pairs to which a path gives equal bar positions.

    Args:
        times, positions: (P,) the path's beat times (s) and bar positions.
        beat_times: (B,) the beats the windows were found on; starts, lags, weights: (N,) the windows.
    """
    a = np.asarray(starts)[:, None] + np.arange(window)[None, :]            # (N, W)
    b = a + np.asarray(lags)[:, None]

    def nearest(t):
        k = np.clip(np.searchsorted(times, t), 1, len(times) - 1)
        return np.where(np.abs(t - times[k - 1]) <= np.abs(times[k] - t), k - 1, k)

    same = positions[nearest(beat_times[a])] == positions[nearest(beat_times[b])]
    w = np.asarray(weights, dtype=float)
    return float((same.mean(axis=1) * w).sum() / w.sum())


def prefer_repeating(timbre: np.ndarray, frame_rate: float, decoded, steady):
    """``decoded`` or ``steady`` (BeatPaths: with phase changes, and decoded without any), by the repetitions
    of the song (see the module doc); ``timbre (F, d)`` the song's frame features."""
    frames = np.asarray(decoded.frames)
    starts, lags, similarity = repeated_windows(beat_means(timbre, frames))
    if len(starts) < MIN_WINDOWS or len(steady.frames) < 2:
        return decoded
    beat_times = frames / frame_rate
    args = (beat_times, starts, lags, similarity)
    kept = bar_agreement(beat_times, decoded.bar_positions, *args)
    held = bar_agreement(np.asarray(steady.frames) / frame_rate, steady.bar_positions, *args)
    return steady if held >= kept + AGREEMENT_MARGIN else decoded
