# SPDX-License-Identifier: GPL-3.0-or-later
"""Baselines the model is measured against: pasting real training windows.

Both baselines choose, for every bar n of the target beat grid, one window
(dance d, bar m) of the training dances, take that dance's own motion over
the window's normalised time t ∈ [-0.5, 1.0) (bar position m + t of *its*
grid, so tempo differences disappear as they do for the model), and
cross-fade consecutive windows with :mod:`..model.blend` exactly as generation does:

* :func:`random_cut_and_paste` — a uniformly random training window per bar
  (seeded);
* :func:`music_retrieval` — the conventional music-driven approach the paper
  improves on: per bar, the training window whose music window (MFCC + ΔMFCC,
  (S, 32) on the shared window grid) is nearest in Euclidean distance, after
  standardising each of the 32 feature dimensions by the training music
  windows' mean and standard deviation.  Only training dances with audio can
  be retrieved.

The third reference, the real dance, needs no code here: it is the held-out
dance itself at the same frame times.

Shapes: T output frames, N target bars, S window samples, 79 pose dims.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..model import blend
from ..motion.skeleton import POSE_DIM

__all__ = ["SourceDance", "PastedDance", "paste_windows", "random_choices", "random_cut_and_paste",
           "retrieval_choices", "music_retrieval", "standardise_music_windows"]


@dataclass
class SourceDance:
    """A training dance whose windows a baseline may paste.

    Attributes:
        name: a label.
        grid: its beat grid (``beats.BeatGrid``-like: ``position_to_time``), in
            the time axis ``pose_at`` takes.
        bars: (M,) bars whose whole window [m - 0.5, m + 1.0) lies inside the dance.
        pose_at: function ``times (K,) seconds -> (K, 79)`` poses of the dance.
        music_windows: (M, S, 32) feature windows of those bars, or None (no audio).
    """

    name: str
    grid: object
    bars: np.ndarray
    pose_at: Callable[[np.ndarray], np.ndarray]
    music_windows: np.ndarray | None = None


@dataclass
class PastedDance:
    """A baseline's output.

    Attributes:
        pose: (T, 79) cross-faded poses at the requested frame times.
        choices: (N, 2) int ``[source dance index, source bar]`` per target bar.
        names: the source dances' names (index into it with ``choices[:, 0]``).
    """

    pose: np.ndarray
    choices: np.ndarray
    names: list[str] = field(default_factory=list)


def paste_windows(sources: Sequence[SourceDance], choices, target_grid, target_bars,
                  frame_times) -> np.ndarray:
    """Cross-fade the chosen source windows onto the target's frames.

    Args:
        sources: the training dances.
        choices: (N, 2) ``[source index, source bar]`` for each target bar.
        target_grid: the target's beat grid (``time_to_position``).
        target_bars: (N,) consecutive target bars.
        frame_times: (T,) output frame times on the target grid's time axis.

    Returns:
        (T, 79) poses.
    """
    choices = np.asarray(choices, dtype=int).reshape(-1, 2)
    target_bars = np.asarray(target_bars)
    frame_times = np.asarray(frame_times, dtype=float)
    if choices.shape[0] != target_bars.size:
        raise ValueError(f"one choice per target bar: {choices.shape[0]} vs {target_bars.size}")
    positions = np.asarray(target_grid.time_to_position(frame_times), dtype=float)
    frames = blend.window_frames(positions, target_bars)
    # one pose_at call per source dance, for all the windows it supplies
    requests: dict[int, list[tuple[int, np.ndarray]]] = {}
    for n, ((idx, t), (d, m)) in enumerate(zip(frames, choices)):
        src_times = np.asarray(sources[d].grid.position_to_time(m + t), dtype=float)
        requests.setdefault(int(d), []).append((n, src_times))
    window_poses: list[np.ndarray | None] = [None] * len(frames)
    for d, items in requests.items():
        all_times = np.concatenate([times for _, times in items]) if items else np.zeros(0)
        poses = np.asarray(sources[d].pose_at(all_times), dtype=float) if all_times.size else \
            np.zeros((0, POSE_DIM))
        if poses.shape != (all_times.size, POSE_DIM):
            raise ValueError(f"{sources[d].name}: pose_at returned {poses.shape}, "
                             f"expected ({all_times.size}, {POSE_DIM})")
        start = 0
        for n, times in items:
            window_poses[n] = poses[start:start + times.size]
            start += times.size
    return blend.blend_windows(frame_times.size, frames, window_poses)


def _all_windows(sources: Sequence[SourceDance]) -> np.ndarray:
    pairs = [(d, int(m)) for d, s in enumerate(sources) for m in np.asarray(s.bars)]
    if not pairs:
        raise ValueError("the training dances have no complete window to paste")
    return np.array(pairs, dtype=int)


def random_choices(sources: Sequence[SourceDance], num_bars: int, *, seed: int = 0) -> np.ndarray:
    """(num_bars, 2) ``[source, bar]``: uniformly drawn training windows (any dance, any bar), seeded."""
    pool = _all_windows(sources)
    rng = np.random.default_rng(seed)
    return pool[rng.integers(0, pool.shape[0], size=int(num_bars))]


def random_cut_and_paste(sources: Sequence[SourceDance], target_grid, target_bars, frame_times,
                         *, seed: int = 0) -> PastedDance:
    """Random cut-and-paste: a uniformly drawn training window (any dance, any bar) per target bar."""
    choices = random_choices(sources, np.asarray(target_bars).size, seed=seed)
    pose = paste_windows(sources, choices, target_grid, target_bars, frame_times)
    return PastedDance(pose=pose, choices=choices, names=[s.name for s in sources])


def standardise_music_windows(train, query) -> tuple[np.ndarray, np.ndarray]:
    """Both ``train (M, S, F)`` and ``query (N, S, F)`` scaled by train's per-dimension mean and std."""
    train = np.asarray(train, dtype=float)
    query = np.asarray(query, dtype=float)
    mean = train.mean(axis=(0, 1))
    std = train.std(axis=(0, 1))
    std = np.where(std > 1e-12, std, 1.0)
    return (train - mean) / std, (query - mean) / std


def retrieval_choices(sources: Sequence[SourceDance], target_music_windows) -> np.ndarray:
    """(N, 2) ``[source, bar]``: per target music window ``(N, S, F)``, the training window with the nearest music.

    Raises:
        ValueError: no training dance has music.
    """
    query = np.asarray(target_music_windows, dtype=float)
    pairs, feats = [], []
    for d, s in enumerate(sources):
        if s.music_windows is None:
            continue
        mw = np.asarray(s.music_windows, dtype=float)
        if mw.shape[0] != np.asarray(s.bars).size:
            raise ValueError(f"{s.name}: one music window per bar is needed")
        pairs.extend((d, int(m)) for m in np.asarray(s.bars))
        feats.append(mw)
    if not pairs:
        raise ValueError("music retrieval needs at least one training dance with music")
    train, q = standardise_music_windows(np.concatenate(feats, axis=0), query)
    flat_t = train.reshape(train.shape[0], -1)
    flat_q = q.reshape(q.shape[0], -1)
    # squared distances without forming all differences: |q|² - 2 q·t + |t|²
    d2 = (np.sum(flat_q ** 2, axis=1)[:, None] - 2.0 * flat_q @ flat_t.T
          + np.sum(flat_t ** 2, axis=1)[None, :])
    return np.array(pairs, dtype=int)[np.argmin(d2, axis=1)]


def music_retrieval(sources: Sequence[SourceDance], target_music_windows, target_grid, target_bars,
                    frame_times) -> PastedDance:
    """Music-similarity retrieval: per target bar, the training window whose music window is nearest.

    Args:
        sources: the training dances; only those with ``music_windows`` are searched.
        target_music_windows: (N, S, F) the target song's feature windows, one per target bar.
        target_grid, target_bars, frame_times: as :func:`paste_windows`.

    Raises:
        ValueError: no training dance has music, or not one music window per target bar.
    """
    target_bars = np.asarray(target_bars)
    if np.shape(target_music_windows)[0] != target_bars.size:
        raise ValueError(f"one music window per target bar: {np.shape(target_music_windows)[0]} "
                         f"vs {target_bars.size}")
    choices = retrieval_choices(sources, target_music_windows)
    pose = paste_windows(sources, choices, target_grid, target_bars, frame_times)
    return PastedDance(pose=pose, choices=choices, names=[s.name for s in sources])
