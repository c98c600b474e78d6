# SPDX-License-Identifier: GPL-3.0-or-later
"""Cross-fading per-bar windows of poses into one pose sequence (paper §2.5, fig. 4).

The window of bar n covers bar positions [n - 0.5, n + 1.0) (normalised time
t = position - n ∈ [-0.5, 1.0)).  Consecutive windows n and n+1 overlap on
beats 3–4 of bar n (window n's t ∈ [0.5, 1.0), window n+1's t ∈ [-0.5, 0.0));
there window n fades out and window n+1 fades in linearly::

    w_{n+1} = 2 t_n - 1,   w_n = 1 - w_{n+1}     (t_n = position - n ∈ [0.5, 1))

Each window's quaternion tracks are made sign-continuous and, as a whole,
aligned to the hemisphere of the window they fade into; they are blended by
normalised lerp; the centre position is lerped.  A frame covered by
one window only takes it whole.

Ends: frames before the first window's start hold the first window's pose at
t = -0.5, frames after the last window's end hold the last window's pose at
t = 1.0 (its edge value, so the motion is continuous into the hold).

Shapes: T output frames, N windows, T_n frames of window n, 79 pose dims.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..motion import quat
from ..motion.skeleton import POSE_DIM, POSE_ROTATION_BONES
from .windows import WINDOW_END, WINDOW_START

__all__ = ["WINDOW_START", "WINDOW_END", "SOLO_SPAN", "solo_mask", "window_frames", "crossfade_weight", "blend_windows"]
#: The part of a window (normalised time) that no neighbour blends into: beats 1–2.
SOLO_SPAN = (0.0, 0.5)
#: Weight floor so a frame covered by a single window at its very edge still takes it.
_WEIGHT_FLOOR = 1e-9


def solo_mask(t) -> np.ndarray:
    """(S,) bool: which of the normalised times ``t (S,)`` lie in :data:`SOLO_SPAN`."""
    t = np.asarray(t, dtype=float)
    return (t >= SOLO_SPAN[0]) & (t < SOLO_SPAN[1])


def window_frames(frame_positions: np.ndarray, bars: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Which output frames each window supplies, and at which normalised times.

    Args:
        frame_positions: (T,) bar positions of the output frames, non-decreasing.
        bars: (N,) consecutive integers (bar n's window), N ≥ 1.

    Returns:
        per window, ``(frame_index (T_n,) int, t (T_n,))`` with t ∈ [-0.5, 1.0]:
        the frames inside its span, plus for the first window the frames before
        it (t clamped to -0.5) and for the last window the frames after it
        (t clamped to 1.0).
    """
    p = np.asarray(frame_positions, dtype=float)
    bars = np.asarray(bars)
    if bars.ndim != 1 or bars.size == 0:
        raise ValueError("at least one window is needed")
    if bars.size > 1 and np.any(np.diff(bars) != 1):
        raise ValueError("window bars must be consecutive integers")
    if p.size > 1 and np.any(np.diff(p) < 0):
        raise ValueError("frame positions must be non-decreasing")
    out = []
    last = bars.size - 1
    for n, bar in enumerate(bars):
        lo = -np.inf if n == 0 else bar + WINDOW_START
        hi = np.inf if n == last else bar + WINDOW_END
        i0, i1 = np.searchsorted(p, [lo, hi], side="left")
        idx = np.arange(i0, i1)
        t = np.clip(p[idx] - bar, WINDOW_START, WINDOW_END)
        out.append((idx, t))
    return out


def crossfade_weight(t: np.ndarray) -> np.ndarray:
    """Linear fade of a window at normalised times ``t (...)``: in over [-0.5, 0), 1 over [0, 0.5), out over [0.5, 1.0].

    Overlapping neighbours' weights sum to 1 (window n at t, window n+1 at t - 1).
    """
    t = np.asarray(t, dtype=float)
    w = np.ones_like(t)
    w = np.where(t < 0.0, (t - WINDOW_START) / 0.5, w)
    w = np.where(t >= 0.5, (WINDOW_END - t) / 0.5, w)
    return np.clip(w, 0.0, 1.0)


def blend_windows(num_frames: int, frames: Sequence[tuple[np.ndarray, np.ndarray]],
                  window_poses: Sequence[np.ndarray]) -> np.ndarray:
    """Cross-fade windows into one pose sequence.

    Args:
        num_frames: T.
        frames: per window ``(frame_index (T_n,), t (T_n,))`` from :func:`window_frames`.
        window_poses: per window (T_n, 79) poses at those frames (quaternions
            need not be unit length or sign-consistent).

    Returns:
        (T, 79) float64 poses with unit quaternions, sign-continuous along time.
    """
    if len(frames) != len(window_poses):
        raise ValueError("one pose array per window is needed")
    n_rot = len(POSE_ROTATION_BONES)
    acc = np.zeros((num_frames, POSE_DIM))
    wsum = np.zeros(num_frames)
    covered = np.zeros(num_frames, dtype=bool)
    for (idx, t), poses in zip(frames, window_poses):
        poses = np.asarray(poses, dtype=float)
        if poses.shape != (idx.size, POSE_DIM):
            raise ValueError(f"window poses must be ({idx.size}, {POSE_DIM}), got {poses.shape}")
        if idx.size == 0:
            continue
        w = np.maximum(crossfade_weight(t), _WEIGHT_FLOOR)
        contrib = poses.copy()
        q = quat.make_continuous(quat.normalize(contrib[:, 3:].reshape(-1, n_rot, 4)))   # (T_n, 19, 4)
        # one sign per bone for the whole window: the hemisphere of what it fades into
        side = np.einsum("tkc,tkc->k", q, acc[idx, 3:].reshape(-1, n_rot, 4))
        q = np.where(side[None, :, None] < 0.0, -q, q)
        contrib[:, 3:] = q.reshape(-1, 4 * n_rot)
        acc[idx] += w[:, None] * contrib
        wsum[idx] += w
        covered[idx] = True
    if not np.all(covered):
        raise ValueError("some output frames are covered by no window")
    out = acc / wsum[:, None]
    q = quat.make_continuous(quat.normalize(out[:, 3:].reshape(-1, n_rot, 4)))
    out[:, 3:] = q.reshape(-1, 4 * n_rot)
    return out
