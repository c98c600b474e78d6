# SPDX-License-Identifier: GPL-3.0-or-later
"""Splicing new keys for a region of frames into a bone track, every key outside it kept as it was.

A directed dance (``directing``) changes a region of frames ``[first, last]``; the new motion
(``target``, every frame of the region) fades from the old one and back inside it, so near both
edges it *is* the old one (``still_left`` / ``still_right``: the last frame of the left margin and the
first of the right one where the target is still the old playback).  Per track
:func:`splice_track` keys the region so that

* every key before the region and after it is the same key: same frame, value and curve bytes;
* an old key inside the left margin is kept too (the anchor: the motion up to it is the old one); with
  none there, a new key at ``first`` with the old playback's value, whose curve is the part of the
  old curve up to ``first`` (:func:`split_curve`, so the motion before ``first`` plays as it did);
* an old key inside the right margin keeps its frame and value (the anchor: everything after it is
  the old motion) and gets the curve of the new segment ending on it; with none there, a new key at
  ``last`` with the old playback's value (the old key after the region keeps its curve bytes);
* the keys between the anchors are the key reduction (``keyreduce``/``dance_keys.reduce_held``) of
  the target between them, and nothing else of the song is reduced again.

Arrays: a track's keys ``frames (K,)``, ``values (K, 3 or 4)`` and curves ``(K, 4, 4)`` uint8 as
``vmd.BoneTrack`` holds them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .curves import bezier_parameter
from .keysegments import LINEAR_CURVE_BYTES

#: (4, 4) MMD's linear curve on every channel.
LINEAR_CURVES = np.tile(LINEAR_CURVE_BYTES, (4, 1))

__all__ = ["LINEAR_CURVES", "SplicedKeys", "split_curve", "anchors", "splice_keys"]


@dataclass
class SplicedKeys:
    """The region's new keys of one track: ``frames (K,)``, ``values (K, C)``, ``curves (K, 4, 4)``, and
    the old keys it replaces: those with frames in ``[drop_from, drop_to]`` (the right anchor's old key
    included, since its curve bytes change)."""

    frames: np.ndarray
    values: np.ndarray
    curves: np.ndarray
    drop_from: int
    drop_to: int


def split_curve(curve: np.ndarray, fraction: float) -> np.ndarray:
    """(4, 4) uint8 the MMD curves (per channel x1, y1, x2, y2 on 0..127) of the part of a segment
    up to ``fraction`` (0..1) of its frames: de Casteljau's left half of each channel's bezier at the
    parameter where x = ``fraction``, scaled back to the unit box (clipped to MMD's 0..127)."""
    c = np.asarray(curve, dtype=float) / 127.0
    out = np.empty((4, 4))
    for ch in range(4):
        x1, y1, x2, y2 = c[ch]
        s = float(bezier_parameter(np.array([fraction]), np.array([x1]), np.array([x2]))[0])
        p = np.array([[0.0, 0.0], [x1, y1], [x2, y2], [1.0, 1.0]])
        a = p[0] + s * (p[1] - p[0])
        m = p[1] + s * (p[2] - p[1])
        b = a + s * (m - a)
        e = b + s * ((m + s * (p[2] + s * (p[3] - p[2]) - m)) - b)
        if e[0] <= 1e-9 or abs(e[1]) <= 1e-9:
            out[ch] = LINEAR_CURVE_BYTES.astype(float) / 127.0
            continue
        out[ch] = [a[0] / e[0], a[1] / e[1], b[0] / e[0], b[1] / e[1]]
    return np.clip(np.round(out * 127.0), 0, 127).astype(np.uint8)


def anchors(frames: np.ndarray, first: int, still_left: int, still_right: int, last: int) -> tuple[int | None, int | None]:
    """(index of the left anchor key or None, index of the right anchor key or None) among old key
    ``frames (K,)``: the last key in [first, still_left], the first in [still_right, last]."""
    frames = np.asarray(frames)
    left = np.flatnonzero((frames >= first) & (frames <= still_left))
    right = np.flatnonzero((frames >= still_right) & (frames <= last))
    return (int(left[-1]) if left.size else None), (int(right[0]) if right.size else None)


def splice_keys(old_frames: np.ndarray, old_values: np.ndarray, old_curves: np.ndarray, old_playback_first,
                old_playback_last, first: int, still_left: int, still_right: int, last: int, reduce):
    """The new keys of one track for the region ``[first, last]`` (module doc).

    Args:
        old_frames, old_values, old_curves: the track's old keys (K,), (K, C), (K, 4, 4).
        old_playback_first, old_playback_last: (C,) what the old keys play at ``first`` and ``last``.
        reduce: ``reduce(a, b) -> (frames (J,) in a..b, values (J, C), curves (J, 4, 4))``: the key
            reduction of the target over frames a..b (a and b both keyed, unless the track holds
            still, when only a is).

    Returns:
        :class:`SplicedKeys`.
    """
    old_frames = np.asarray(old_frames, dtype=np.int64)
    li, ri = anchors(old_frames, first, still_left, still_right, last)
    frames, values, curves = [], [], []
    if li is not None:                                    # an old key in the left margin: kept
        a = int(old_frames[li])
        drop_from = a + 1
    else:                                                 # a new key at `first` on the old curve
        a = first
        drop_from = first
        after = np.flatnonzero(old_frames >= first)
        before = np.flatnonzero(old_frames < first)
        curve = LINEAR_CURVES.copy()
        if after.size and before.size:
            k0, k1 = int(before[-1]), int(after[0])
            if old_frames[k1] > first:
                fraction = (first - old_frames[k0]) / float(old_frames[k1] - old_frames[k0])
                curve = split_curve(old_curves[k1], fraction)
            else:
                curve = np.asarray(old_curves[k1], dtype=np.uint8)
        frames.append(first)
        values.append(np.asarray(old_playback_first, dtype=float))
        curves.append(curve)
    if ri is not None:
        b = int(old_frames[ri])
        drop_to = b
        end_value = np.asarray(old_values[ri], dtype=float)
    else:
        b = last
        drop_to = last
        end_value = np.asarray(old_playback_last, dtype=float)
    kf, kv, kc = reduce(a, b)
    kf = np.asarray(kf, dtype=np.int64)
    inner = (kf > a) & (kf < b)
    frames.extend(kf[inner].tolist())
    values.extend(list(np.asarray(kv, dtype=float)[inner]))
    curves.extend(list(np.asarray(kc, dtype=np.uint8)[inner]))
    end_curve = np.asarray(kc[-1], dtype=np.uint8) if kf.size and kf[-1] == b else LINEAR_CURVES.copy()
    frames.append(b)                                      # the right anchor (b > a: the margins do not meet)
    values.append(end_value)
    curves.append(end_curve)
    width = np.asarray(old_values).shape[1] if np.asarray(old_values).ndim == 2 else len(end_value)
    return SplicedKeys(frames=np.asarray(frames, dtype=np.int64),
                       values=np.asarray(values, dtype=float).reshape(-1, width),
                       curves=np.asarray(curves, dtype=np.uint8).reshape(-1, 4, 4),
                       drop_from=drop_from, drop_to=drop_to)
