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

__all__ = ["LINEAR_CURVES", "SplicedKeys", "Region", "Span", "split_curve", "key_span", "splice_keys", "reduce_spans"]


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


@dataclass(frozen=True)
class Region:
    """The frames of a region (module doc): ``first .. last``, the old motion kept up to ``still_left``
    and from ``still_right`` on; ``open_left`` / ``open_right``: the region starts / ends the song
    (nothing old to keep on that side)."""

    first: int
    still_left: int
    still_right: int
    last: int
    open_left: bool = False
    open_right: bool = False


def key_span(old_frames: np.ndarray, region: Region) -> tuple[int, int, int | None, int | None]:
    """(a, b, left anchor index or None, right anchor index or None): the frames a .. b one track's
    new keys are reduced over, from its old key ``frames (K,)``: a = the last old key in the left
    margin (else ``first``), b = the first old key in the right margin (else ``last``)."""
    f = np.asarray(old_frames)
    left = np.flatnonzero((f >= region.first) & (f <= region.still_left)) if not region.open_left else []
    right = np.flatnonzero((f >= region.still_right) & (f <= region.last)) if not region.open_right else []
    li = int(left[-1]) if len(left) else None
    ri = int(right[0]) if len(right) else None
    return (region.first if li is None else int(f[li])), (region.last if ri is None else int(f[ri])), li, ri


def splice_keys(old_frames: np.ndarray, old_values: np.ndarray, old_curves: np.ndarray, old_playback_first,
                old_playback_last, region: Region, reduced) -> SplicedKeys:
    """The new keys of one track for ``region`` (module doc).

    Args:
        old_frames, old_values, old_curves: the track's old keys (K,), (K, C), (K, 4, 4).
        old_playback_first, old_playback_last: (C,) what the old keys play at ``first`` and ``last``.
        reduced: ``(frames (J,), values (J, C), curves (J, 4, 4))`` the key reduction of the new motion
            over the frames a .. b of :func:`key_span` (both keyed).

    Returns:
        :class:`SplicedKeys`.
    """
    old_frames = np.asarray(old_frames, dtype=np.int64)
    a, b, li, ri = key_span(old_frames, region)
    kf, kv, kc = (np.asarray(x) for x in reduced)
    frames, values, curves = [], [], []
    if region.open_left:                                  # the song's start: the new keys from `first`
        drop_from = region.first
        frames.append(int(kf[0]))
        values.append(np.asarray(kv[0], dtype=float))
        curves.append(np.asarray(kc[0], dtype=np.uint8))
    elif li is not None:                                  # an old key in the left margin: kept
        drop_from = a + 1
    else:                                                 # a new key at `first` on the old curve
        drop_from = region.first
        after = np.flatnonzero(old_frames >= region.first)
        before = np.flatnonzero(old_frames < region.first)
        curve = LINEAR_CURVES.copy()
        if after.size and before.size:
            k0, k1 = int(before[-1]), int(after[0])
            if old_frames[k1] > region.first:
                fraction = (region.first - old_frames[k0]) / float(old_frames[k1] - old_frames[k0])
                curve = split_curve(old_curves[k1], fraction)
            else:
                curve = np.asarray(old_curves[k1], dtype=np.uint8)
        frames.append(region.first)
        values.append(np.asarray(old_playback_first, dtype=float))
        curves.append(curve)
    if ri is not None:
        end_value = np.asarray(old_values[ri], dtype=float)
    elif region.open_right:
        end_value = np.asarray(kv[-1], dtype=float)
    else:
        end_value = np.asarray(old_playback_last, dtype=float)
    inner = (kf > a) & (kf < b)
    frames.extend(kf[inner].tolist())
    values.extend(list(np.asarray(kv, dtype=float)[inner]))
    curves.extend(list(np.asarray(kc, dtype=np.uint8)[inner]))
    frames.append(b)                                      # the right anchor (b > a: the margins do not meet)
    values.append(end_value)
    curves.append(np.asarray(kc[-1], dtype=np.uint8) if kf[-1] == b else LINEAR_CURVES.copy())
    width = np.asarray(old_values).shape[1] if np.asarray(old_values).ndim == 2 else end_value.size
    return SplicedKeys(frames=np.asarray(frames, dtype=np.int64),
                       values=np.asarray(values, dtype=float).reshape(-1, width),
                       curves=np.asarray(curves, dtype=np.uint8).reshape(-1, 4, 4),
                       drop_from=drop_from, drop_to=b)


#: How far (MMD units) a padded location track jumps beside its span: no segment can cross it.
_PAD_LIFT = 1000.0


@dataclass
class Span:
    """One track's samples to reduce for :func:`reduce_spans`: frames ``start .. start + n − 1`` of
    ``rotations (n, 4)`` or ``locations (n, 3)``; ``held (n,)`` bool runs a location holds still on
    (``dance_keys.reduce_held``) or None."""

    start: int
    rotations: np.ndarray | None = None
    locations: np.ndarray | None = None
    held: np.ndarray | None = None


def _padded(values: np.ndarray, before: int, after: int, rotation: bool) -> np.ndarray:
    """``values (n, C)`` with ``before`` / ``after`` samples either side that jump away from its ends
    (half a turn, or :data:`_PAD_LIFT` units) and hold: no segment crosses a jump within any tolerance."""
    from . import quat

    if rotation:
        turn = np.array([1.0, 0.0, 0.0, 0.0])
        lo, hi = quat.multiply(values[0], turn), quat.multiply(values[-1], turn)
    else:
        lo, hi = values[0] + _PAD_LIFT, values[-1] + _PAD_LIFT
    c = values.shape[1]
    return np.r_[np.broadcast_to(lo, (before, c)), values, np.broadcast_to(hi, (after, c))]


def reduce_spans(spans: list, *, fps: float, tolerance, preferred: np.ndarray | None = None) -> list:
    """The key reduction of many tracks' spans of frames in one batched ``keyreduce.reduce_tracks``
    call: every span is placed on the frames of all of them, padded either side by a jump no segment
    can cross and then holding still, so that each keys its own first and last frame; the held
    locations are made ``dance_keys.HeldSeries`` (their runs' inner frames taken out, as
    ``dance_keys.reduce_held`` does) and reduced together in one more call (:func:`_reduce_held_spans`).
    ``preferred (F,)`` bool: the song's frames keys prefer (beats, half-beats), or None.

    Returns per span ``(frames (J,) song frames, values (J, 3 or 4), curves (J, 4, 4))``, the first
    and last frame of the span among them.
    """
    from .keyreduce import TrackSamples, reduce_tracks

    out: list = [None] * len(spans)
    batch = [j for j, s in enumerate(spans) if s.held is None]
    if batch:
        lo = min(spans[j].start for j in batch)
        hi = max(spans[j].start + (spans[j].rotations if spans[j].rotations is not None else spans[j].locations).shape[0]
                 for j in batch) - 1
        lo_pad, hi_pad = lo - 1, hi + 1                                   # one padded frame at least either side
        tracks = []
        for j in batch:
            s = spans[j]
            rotation = s.rotations is not None
            values = np.asarray(s.rotations if rotation else s.locations, dtype=float)
            before, after = s.start - lo_pad, hi_pad - (s.start + values.shape[0] - 1)
            padded = _padded(values, before, after, rotation)
            tracks.append(TrackSamples(f"span{j}", rotations=padded) if rotation else
                          TrackSamples(f"span{j}", locations=padded))
        pref = None
        if preferred is not None:
            pref = np.zeros(hi_pad - lo_pad + 1, dtype=bool)
            inside = np.arange(max(lo_pad, 0), min(hi_pad, preferred.size - 1) + 1)
            pref[inside - lo_pad] = preferred[inside]
        reduced = reduce_tracks(tracks, fps=fps, preferred=pref, tolerance=tolerance)
        for t, j in enumerate(batch):
            s = spans[j]
            rotation = s.rotations is not None
            values = np.asarray(s.rotations if rotation else s.locations, dtype=float)
            n = values.shape[0]
            keys = np.asarray(reduced.frames[t]) + lo_pad - s.start            # indices into the span
            inside = (keys >= 0) & (keys < n)
            curves = np.asarray(reduced.curves[t], dtype=np.uint8)[inside]
            if rotation and reduced.rotations and reduced.rotations[t] is not None:
                vals = np.asarray(reduced.rotations[t], dtype=float)[inside]
            else:
                vals = values[keys[inside]]
            keys = keys[inside]
            if keys.size == 0 or keys[0] != 0:                             # (a jump keyed a frame off)
                keys, vals, curves = np.r_[0, keys], np.r_[values[:1], vals], np.r_[LINEAR_CURVES[None], curves]
            if keys[-1] != n - 1:
                keys, vals, curves = np.r_[keys, n - 1], np.r_[vals, values[-1:]], np.r_[curves, LINEAR_CURVES[None]]
            out[j] = (keys + s.start, vals, curves)
    held = [j for j, s in enumerate(spans) if s.held is not None]
    if held:
        _reduce_held_spans(spans, held, out, fps=fps, tolerance=tolerance)
    return out


def _reduce_held_spans(spans, batch, out, *, fps, tolerance) -> None:
    """:func:`reduce_spans` of the held location spans ``batch`` (indices), into ``out``: each made a
    ``dance_keys.HeldSeries`` (or left as it is without a held run), padded after its end to the
    longest, reduced in one call (no preferred frames: the series' frames are their own)."""
    from .dance_keys import held_series
    from .keyreduce import TrackSamples, reduce_tracks

    series = [held_series(spans[j].locations, spans[j].held) for j in batch]
    values = [np.asarray(spans[j].locations, dtype=float) if h is None else h.lifted for j, h in zip(batch, series)]
    length = max(v.shape[0] for v in values) + 1
    tracks = [TrackSamples(f"span{j}", locations=_padded(v, 0, length - v.shape[0], False))
              for j, v in zip(batch, values)]
    reduced = reduce_tracks(tracks, fps=fps, tolerance=tolerance)
    for t, (j, h, v) in enumerate(zip(batch, series, values)):
        n = v.shape[0]
        keys = np.asarray(reduced.frames[t])
        inside = keys < n
        keys, curves = keys[inside], np.asarray(reduced.curves[t], dtype=np.uint8)[inside]
        if keys[-1] != n - 1:
            keys, curves = np.r_[keys, n - 1], np.r_[curves, LINEAR_CURVES[None]]
        if h is None:
            out[j] = (keys + spans[j].start, v[keys], curves)
        else:
            frames = h.frames_of(keys)
            out[j] = (frames + spans[j].start, h.values[frames], h.curves_of(keys, curves))
