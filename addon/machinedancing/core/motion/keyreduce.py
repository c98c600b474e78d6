# SPDX-License-Identifier: GPL-3.0-or-later
"""Key reduction: sparse MMD bezier keys that play a dense dance back within tolerances.

From a track's samples at every frame, :func:`reduce_tracks` chooses, per track,
the frames to key and the bezier curves of the segments between keys (MMD's
per-channel curves: X, Y, Z of a position, one curve for a rotation; bytes
0..127), with as few keys as it can, so that every segment is feasible
(:mod:`.keysegments`: MMD's playback within :class:`~.keysegments.Tolerance` of
the dense motion at every frame).  Every step is batched over all tracks and
segments:

1. start with a key every :data:`INITIAL_STEP` frames;
2. split every infeasible segment at its worst frame (the frame the linear
   interpolation misses most, or where the fitted curve misses most), moved to a
   nearby preferred frame (beats and half-beats) when there is one, until every
   segment is feasible (a one-frame segment always is);
3. remove every key whose two segments can be one (alternating keys, so that
   removals are independent), until none can; then each remaining key of the
   starting grid together with a neighbour where the two can go;
4. move keys onto preferred frames within :data:`BEAT_REACH` frames where both
   segments stay feasible, then remove keys again.

On the shared dances this is within 2 % of the key count of a greedy
longest-segment search with the same feasibility test.

Arrays: T samples; a track's keys are indices 0..T-1 into them (the first and
last sample are always keys, except for a track that holds still, which gets
one key).  Quaternions x, y, z, w.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat
from .keysegments import LINEAR_CURVE_BYTES as _LINEAR
from .keysegments import SegmentEvaluator, Tolerance, TrackSamples, evaluate

__all__ = ["Tolerance", "TrackSamples", "ReducedKeys", "reduce_tracks", "preferred_frames",
           "INITIAL_STEP", "BEAT_REACH"]

#: Frames between the keys the search starts from.
INITIAL_STEP = 32
#: How far (frames) a key may move to sit on a beat or half-beat.
BEAT_REACH = 2
_MAX_MERGE_ROUNDS = 8
#: Longest segment (frames) a merge makes: bounds the work on a bone that holds for minutes.
MAX_SEGMENT = 900


@dataclass
class ReducedKeys:
    """The keys chosen for each track.

    Attributes:
        names: (B,) track names.
        frames: B arrays (K_b,) int of key indices into the dense samples, increasing.
        curves: B arrays (K_b, 4, 4) uint8 ``[channel X, Y, Z, R][x1, y1, x2, y2]``: row k shapes
            the segment ending on key k (row 0 is linear).
        rotations: B arrays (K_b, 4) of the rotation keys' values (None for a track without
            rotations): the dense rotation moved off a bending path
            (:func:`.keysegments.offset_key_rotations`, within the tolerance); locations are
            keyed at their dense values.
        n_frames: T; fps: samples per second.
        max_rotation_error_deg, max_position_error: worst error of MMD's playback over all tracks.
        preferred_fraction: share of keys (frames 0 and T-1 left out) on preferred frames
            (nan without preferred frames).
    """

    names: list
    frames: list
    curves: list
    n_frames: int
    fps: float
    max_rotation_error_deg: float = 0.0
    max_position_error: float = 0.0
    preferred_fraction: float = float("nan")
    tolerance: Tolerance = field(default_factory=Tolerance)
    rotations: list = field(default_factory=list)

    @property
    def key_count(self) -> int:
        return int(sum(f.shape[0] for f in self.frames))

    def keys_per_bone_per_second(self) -> float:
        """Mean keys per track per second of the dance."""
        seconds = max(self.n_frames - 1, 1) / self.fps
        return self.key_count / max(len(self.frames), 1) / seconds


def preferred_frames(grid, n_frames: int, fps: float, *, time_offset: float = 0.0) -> np.ndarray:
    """``(T,)`` bool: the frames nearest each beat and half-beat of ``grid`` (frame i at time
    ``time_offset + i / fps``, seconds on the grid's time axis; a tie goes to the later frame)."""
    mask = np.zeros(n_frames, dtype=bool)
    if grid is None or n_frames == 0:
        return mask
    times = np.asarray(grid.times, dtype=float)
    halves = 0.5 * (times[1:] + times[:-1])
    idx = np.floor((np.concatenate([times, halves]) - time_offset) * fps + 0.5).astype(np.int64)
    idx = idx[(idx >= 0) & (idx < n_frames)]
    mask[idx] = True
    return mask



# ----------------------------------------------------------------------------- choosing keys

def _snap(split: np.ndarray, a: np.ndarray, c: np.ndarray, preferred: np.ndarray | None) -> np.ndarray:
    """Move split frames to the nearest preferred frame within reach (strictly inside (a, c))."""
    if preferred is None or not np.any(preferred):
        return split
    out = split.copy()
    reach = np.clip((c - a) // 6, 1, BEAT_REACH + 1)
    done = preferred[split]
    for dist in range(1, BEAT_REACH + 2):
        for sign in (-1, 1):
            cand = split + sign * dist
            take = (~done) & (dist <= reach) & (cand > a) & (cand < c)
            take &= preferred[np.clip(cand, 0, preferred.shape[0] - 1)]
            out[take] = cand[take]
            done |= take
    return out


def _segments_of(keys: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The segments ``(track, a, c)`` ``(S,)`` each between consecutive keys of every track."""
    bone = np.concatenate([np.full(max(f.shape[0] - 1, 0), b) for b, f in enumerate(keys)])
    a = np.concatenate([f[:-1] for f in keys])
    c = np.concatenate([f[1:] for f in keys])
    return bone.astype(np.int64), a.astype(np.int64), c.astype(np.int64)


def _top_down(m: SegmentEvaluator, keys: list, preferred) -> list:
    """Split infeasible segments until all are feasible; returns the tracks' key frames."""
    done = [[] for _ in keys]
    bone, a, c = _segments_of(keys)
    while bone.shape[0]:
        ev = evaluate(m, bone, a, c)
        good = ev.ok
        split = _snap(ev.split, a, c, preferred)
        keep_b, keep_a, keep_c = bone[good], a[good], c[good]
        for b, x, y in zip(keep_b.tolist(), keep_a.tolist(), keep_c.tolist()):
            done[b].append((x, y))
        bad = ~good
        bb, ba, bc, bm = bone[bad], a[bad], c[bad], split[bad]
        bone = np.concatenate([bb, bb])
        a = np.concatenate([ba, bm])
        c = np.concatenate([bm, bc])
    out = []
    for b, segs in enumerate(done):
        pts = sorted({x for x, _ in segs} | {y for _, y in segs})
        out.append(np.array(pts, dtype=np.int64))
    return out


def _merge(m: SegmentEvaluator, keys: list, tried: np.ndarray | None = None) -> tuple[list, np.ndarray]:
    """Remove keys whose two neighbours can make one segment, until none can (every other key
    in turn, so that the removals of one batch are independent).

    ``tried`` holds the codes (:meth:`SegmentEvaluator.code`) of the merges tried before (an
    earlier call's result): they are not tried again (the same segment fails again).
    Returns the keys and the codes tried so far."""
    tried = np.zeros(0, dtype=np.int64) if tried is None else tried
    for _ in range(_MAX_MERGE_ROUNDS):
        removed = 0
        for phase in (1, 0):
            bone, a, c, idx = [], [], [], []
            for b, f in enumerate(keys):
                i = np.arange(1, f.shape[0] - 1)
                i = i[(i % 2) == phase]
                bone.append(np.full(i.shape[0], b))
                a.append(f[i - 1])
                c.append(f[i + 1])
                idx.append(i)
            bone = np.concatenate(bone).astype(np.int64)
            a = np.concatenate(a).astype(np.int64)
            c = np.concatenate(c).astype(np.int64)
            idx = np.concatenate(idx).astype(np.int64)
            fresh = ~np.isin(m.code(bone, a, c), tried) & (c - a <= MAX_SEGMENT)
            if not np.any(fresh):
                continue
            tried = np.union1d(tried, m.code(bone, a, c)[fresh])
            ev = evaluate(m, bone[fresh], a[fresh], c[fresh])
            gone_b, gone_i = bone[fresh][ev.ok], idx[fresh][ev.ok]
            for b in np.unique(gone_b):
                keys[b] = np.delete(keys[b], gone_i[gone_b == b])
            removed += int(gone_b.shape[0])
        if removed == 0:
            break
    return keys, tried


def _free_start_keys(m: SegmentEvaluator, keys: list, grid: np.ndarray) -> list:
    """Try removing each remaining key of the starting grid together with a neighbour.

    A starting key and a key a split put beside it can both be needless while neither can go
    alone (each single merge misses); removing the pair tests the segment from the key before
    to the key after.  Non-overlapping candidates are applied, the first ones first.
    """
    for side in (-1, 1):
        bone, a, c, gone = [], [], [], []
        for b, f in enumerate(keys):
            i = np.flatnonzero(np.isin(f, grid[1:-1]))
            lo, hi = (i - 1, i) if side < 0 else (i, i + 1)        # the two keys to remove
            ok = (lo >= 1) & (hi <= f.shape[0] - 2)
            lo, hi = lo[ok], hi[ok]
            bone.append(np.full(lo.shape[0], b))
            a.append(f[lo - 1])
            c.append(f[hi + 1])
            gone.append(np.stack([f[lo], f[hi]], axis=-1))
        bone = np.concatenate(bone).astype(np.int64)
        if bone.shape[0] == 0:
            continue
        a = np.concatenate(a).astype(np.int64)
        c = np.concatenate(c).astype(np.int64)
        gone = np.concatenate(gone).astype(np.int64)
        near = c - a <= MAX_SEGMENT
        ev = evaluate(m, bone[near], a[near], c[near])
        touched: set = set()
        removals: dict = {}
        for b, x, y, (g0, g1) in zip(bone[near][ev.ok].tolist(), a[near][ev.ok].tolist(), c[near][ev.ok].tolist(),
                                     gone[near][ev.ok].tolist()):
            if {(b, x), (b, g0), (b, g1), (b, y)} & touched:
                continue
            touched |= {(b, x), (b, g0), (b, g1), (b, y)}
            removals.setdefault(b, []).extend([g0, g1])
        for b, frames in removals.items():
            keys[b] = keys[b][~np.isin(keys[b], frames)]
    return keys


def _slide_to_beats(m: SegmentEvaluator, keys: list, preferred: np.ndarray) -> list:
    """Move keys onto preferred frames within reach where both segments stay feasible."""
    for parity in (1, 0):
        bone, a, c, idx, to = [], [], [], [], []
        for b, f in enumerate(keys):
            i = np.arange(1, f.shape[0] - 1)
            i = i[((i % 2) == parity) & ~preferred[f[i]]]
            if i.shape[0] == 0:
                continue
            target = _snap(f[i], f[i - 1], f[i + 1], preferred)
            moved = target != f[i]
            i, target = i[moved], target[moved]
            bone.append(np.full(i.shape[0], b))
            a.append(f[i - 1])
            c.append(f[i + 1])
            idx.append(i)
            to.append(target)
        if not bone:
            continue
        bone, a, c, idx, to = (np.concatenate(x).astype(np.int64) for x in (bone, a, c, idx, to))
        n = bone.shape[0]
        ev = evaluate(m, np.concatenate([bone, bone]), np.concatenate([a, to]), np.concatenate([to, c]))
        ok = ev.ok[:n] & ev.ok[n:]
        for b, i, t in zip(bone[ok].tolist(), idx[ok].tolist(), to[ok].tolist()):
            keys[b][i] = t
    return keys


def reduce_tracks(tracks: list[TrackSamples], *, fps: float, preferred: np.ndarray | None = None,
                  tolerance: Tolerance | None = None) -> ReducedKeys:
    """Choose keys and curves for ``tracks`` (see the module docstring).

    Args:
        tracks: B tracks of T samples each (rotations (T, 4) and/or locations (T, 3)).
        fps: samples per second (for the statistics).
        preferred: (T,) bool frames keys should sit on when the tolerance allows
            (:func:`preferred_frames`: beats and half-beats), or None.
        tolerance: :class:`Tolerance` (default: 1°, 0.02 units, Blender within 0.01°).

    Returns:
        :class:`ReducedKeys`.
    """
    tolerance = tolerance or Tolerance()
    m = SegmentEvaluator(tracks, tolerance)
    T = m.T
    if preferred is not None:
        preferred = np.asarray(preferred, dtype=bool).reshape(-1)
        if preferred.shape[0] != T:
            raise ValueError(f"preferred must have one flag per frame ({T}), got {preferred.shape[0]}")
    B = len(tracks)
    if T == 1:
        frames = [np.zeros(1, dtype=np.int64) for _ in range(B)]
    else:
        grid = np.unique(np.append(np.arange(0, T, INITIAL_STEP), T - 1))
        if preferred is not None:
            grid = np.unique(np.concatenate([[0, T - 1], _snap(grid[1:-1], grid[1:-1] - INITIAL_STEP // 2,
                                                               grid[1:-1] + INITIAL_STEP // 2, preferred)]))
        frames = _top_down(m, [grid.copy() for _ in range(B)], preferred)
        frames, tried = _merge(m, frames)
        frames = _free_start_keys(m, frames, grid)
        if preferred is not None and np.any(preferred):
            frames = _slide_to_beats(m, frames, preferred)
            frames, _ = _merge(m, frames, tried)
        frames = [_hold_if_still(m, b, f) for b, f in enumerate(frames)]
    return _finish(m, tracks, frames, fps, preferred, tolerance)


def _hold_if_still(m: SegmentEvaluator, b: int, f: np.ndarray) -> np.ndarray:
    """One key for a track that never leaves its first sample's tolerance."""
    if f.shape[0] != 2:
        return f
    still = True
    if m.rot_of[b] >= 0:
        q = m.rot[m.rot_of[b]]
        still &= bool(np.all(np.abs(q @ q[0]) >= m.cos_half))
    if m.loc_of[b] >= 0:
        p = m.loc[m.loc_of[b]]
        still &= bool(np.all(np.linalg.norm(p - p[0], axis=-1) <= m.tol.position))
    return f[:1] if still else f


def _finish(m, tracks, frames, fps, preferred, tolerance) -> ReducedKeys:
    curves = []
    rot_worst = loc_worst = 0.0
    bone, a, c = _segments_of(frames)
    seg_curves = np.zeros((0, 4, 4), dtype=np.uint8)
    if bone.shape[0]:
        seg_curves, rot_err, loc_err = m.recall(bone, a, c)
        rot_worst = float(rot_err.max())
        loc_worst = float(loc_err.max())
    rotations = []
    for b, f in enumerate(frames):
        r = m.rot_of[b]
        rotations.append(None if r < 0 else m.key_rot[r, f].copy())
        if r >= 0:            # the key frames themselves play the key values
            rot_worst = max(rot_worst, float(np.max(quat.angle_between(m.key_rot[r, f], m.rot[r, f]))))
    pos = 0
    for f in frames:
        k = f.shape[0]
        cv = np.broadcast_to(_LINEAR, (k, 4, 4)).copy()
        cv[1:] = seg_curves[pos:pos + k - 1]
        pos += k - 1
        curves.append(cv)
    share = float("nan")
    if preferred is not None and np.any(preferred):
        inner = np.concatenate([f[(f > 0) & (f < m.T - 1)] for f in frames])
        share = float(np.mean(preferred[inner])) if inner.shape[0] else float("nan")
    return ReducedKeys(names=[t.name for t in tracks], frames=frames, curves=curves, n_frames=m.T, fps=float(fps),
                       max_rotation_error_deg=float(np.degrees(rot_worst)), max_position_error=loc_worst,
                       preferred_fraction=share, tolerance=tolerance, rotations=rotations)

