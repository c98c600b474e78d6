# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD keys as Blender F-curves: sparse keys whose bezier handles play MMD's curves.

Given a bone's dense channel values (what MMD plays, at every frame, in the
rig's own channels) and the frames and bezier curves of its MMD track,
:func:`sparse_keys` keeps a key on each VMD key and turns each VMD curve into
free F-curve handles as mmd_tools makes them (``handle_right(k-1) = co(k-1) +
(x1, y1) · Δ``, ``handle_left(k) = co(k-1) + (x2, y2) · Δ``), checked against
the dense values at every frame:

- MMD slerps a rotation with the eased parameter, Blender interpolates the four
  quaternion components one by one (then normalises).  Both give the same
  rotation when the components follow ``t = nlerp_parameter(e, θ)``, so the y
  handles of each rotation segment are refitted to that
  (:func:`..core.motion.keyfit.nlerp_y_controls`), keeping MMD's x handles (the timing);
- a segment one bezier still cannot follow within the tolerance (a long turn)
  is halved at its middle frame, the easing kept exactly (de Casteljau), up to
  :data:`MAX_SPLITS` times; motion that is not the bone's own track (folded
  centre chain or twist bones, IK-driven legs) gets a key per frame where it
  differs.

:func:`track_fcurves` does that for every bone of a retargeted motion: VMD
import, and Generate Dance with reduced keys (whose segments the core's key
reduction already chose short enough for Blender, so nothing is split).
"""
from __future__ import annotations

import numpy as np

from ..core.motion.curves import bezier_parameter
from ..core.motion.keyfit import (HALF_FRAMES_UP_TO, bezier_y, fit_y_controls, nlerp_parameter,
                                   segment_parameters, segment_samples)
from ..core.motion.skeleton import POSE_POSITION_BONE
from . import keyframes
from .keyframes import FCurveKeys, location_path, rotation_path

#: Largest angle (degrees) between a bone's sparse F-curve rotation and the dense one.
ROTATION_TOLERANCE_DEG = 0.005
#: Largest location difference (Blender units) between a sparse F-curve and the dense values.
LOCATION_TOLERANCE = 1e-5
#: Times a segment the F-curves miss is halved (keeping its easing) before it gets a key per frame.
MAX_SPLITS = 3
#: Rotation segments turning less than this (degrees) keep MMD's own y handles: Blender's
#: component-wise playback of them differs from MMD's slerp by well under
#: :data:`ROTATION_TOLERANCE_DEG` (the difference grows as the turn cubed; checked anyway).
UNFITTED_TURN_DEG = 4.0
LINEAR_CURVE = np.array([20, 20, 107, 107], dtype=np.uint8)
LINEAR_CONTROLS = LINEAR_CURVE / 127.0


def _fitted_errors(dense, key_frames, controls, segs, is_quaternion, previous) -> tuple[np.ndarray, np.ndarray]:
    """F-curve controls (K, 4) and the worst errors (S,) of segments ``segs`` (segment k runs from
    key k-1 to key k) against ``dense (T, C)`` at every frame inside.

    The segments take their MMD ``controls (K, 4)``, the rotation y handles refitted to Blender's
    nlerp where they turn more than :data:`UNFITTED_TURN_DEG`
    (:func:`..core.motion.keyfit.fit_y_controls` on the samples of
    :func:`..core.motion.keyfit.nlerp_y_controls`); the other rows keep ``previous (K, 4)``.
    Errors: degrees for quaternions (w, x, y, z), the largest component difference otherwise (0
    for a segment with no frame inside).  The curve parameters are solved once, for the fit and
    the check together (the check's whole frames are among the fit's samples).
    """
    out = previous.copy()
    out[segs] = controls[segs]
    errors = np.zeros(segs.shape[0])
    if segs.shape[0] == 0:
        return out, errors
    f0, f1 = key_frames[segs - 1], key_frames[segs]
    lengths = f1 - f0
    c = out[segs]
    if is_quaternion:
        theta = np.arccos(np.clip(np.abs(np.sum(np.take(dense, f0, axis=0) * np.take(dense, f1, axis=0),
                                                axis=-1)), 0.0, 1.0))
        turning = theta > 0.5 * np.radians(UNFITTED_TURN_DEG)
    else:
        turning = np.zeros(segs.shape[0], dtype=bool)
    # a straight curve (x1 = y1, x2 = y2: most MMD curves, and the pieces of split ones) eases
    # nothing, t = u; the others (and every refitted one) solve Bx(s) = u
    solved = np.flatnonzero(turning | (c[:, 0] != c[:, 1]) | (c[:, 2] != c[:, 3]))
    steps = np.where(turning[solved] & (lengths[solved] <= HALF_FRAMES_UP_TO), 2, 1)
    seg_s, _, s = segment_parameters(lengths[solved], c[solved, 0], c[solved, 2], steps)
    fit = turning[solved]
    if fit.any():
        fitted = solved[fit]
        problem = (np.cumsum(fit) - 1)[seg_s]
        at = fit[seg_s]
        problem, s_fit = problem[at], s[at]
        cf = c[fitted]
        t = nlerp_parameter(bezier_y(s_fit, cf[problem, 1], cf[problem, 3]), theta[fitted][problem])
        starts = np.searchsorted(problem, np.arange(fitted.shape[0]))
        y = fit_y_controls(problem, s_fit, t, np.ones_like(s_fit), cf[:, [1, 3]], starts)
        c[fitted, 1], c[fitted, 3] = y[:, 0], y[:, 1]
        out[segs[fitted], 1], out[segs[fitted], 3] = y[:, 0], y[:, 1]
    row, u = segment_samples(lengths, steps=1)
    if row.shape[0] == 0:
        return out, errors
    start = f0[row]
    frame = start + np.rint(u * lengths[row]).astype(np.int64)
    t = u.copy()
    if solved.shape[0]:
        counts = steps * lengths[solved] - 1
        j = np.arange(seg_s.shape[0]) - (np.cumsum(counts) - counts)[seg_s] + 1
        whole = j % steps[seg_s] == 0                       # the whole frames among the samples
        owner = solved[seg_s[whole]]
        in_solved = np.zeros(segs.shape[0], dtype=bool)
        in_solved[solved] = True
        t[in_solved[row]] = bezier_y(s[whole], c[owner, 1], c[owner, 3])   # (samples come segment by segment)
    v0 = np.take(dense, start, axis=0)        # (np.take and same-shape products: numpy is slow
    pred = v0 + _by_row(t, v0) * (np.take(dense, f1[row], axis=0) - v0)     # at fancy rows and
    target = np.take(dense, frame, axis=0)    # at broadcasting (M, 1) against (M, 4))
    counts = np.bincount(row, minlength=segs.shape[0])
    inside = counts > 0
    first = (np.cumsum(counts) - counts)[inside]          # samples come segment by segment
    if is_quaternion:
        dot = np.abs(np.einsum("ij,ij->i", pred, target))
        cosine = dot / np.sqrt(np.einsum("ij,ij->i", pred, pred))
        worst = np.minimum.reduceat(cosine, first)
        errors[inside] = np.degrees(2.0 * np.arccos(np.clip(worst, 0.0, 1.0)))
    else:
        errors[inside] = np.maximum.reduceat(np.max(np.abs(pred - target), axis=-1), first)
    return out, errors


def _middle_misses(dense, key_frames, controls, segs, tolerance, is_quaternion) -> np.ndarray:
    """(S,) whether MMD's own playback of each segment misses ``dense`` at its middle frame by
    more than 20 tolerances (far more than Blender's interpolation can differ from it)."""
    f0, f1 = key_frames[segs - 1], key_frames[segs]
    mid = (f0 + f1) // 2
    inside = mid > f0
    u = (mid - f0) / np.maximum(f1 - f0, 1)
    c = controls[segs]
    e = u.copy()                                   # a straight curve eases nothing
    curved = (c[:, 0] != c[:, 1]) | (c[:, 2] != c[:, 3])
    if curved.any():
        cc = c[curved]
        e[curved] = bezier_y(bezier_parameter(u[curved], cc[:, 0], cc[:, 2]), cc[:, 1], cc[:, 3])
    v0, v1 = np.take(dense, f0, axis=0), np.take(dense, f1, axis=0)
    if is_quaternion:
        dot = np.sum(v0 * v1, axis=-1)
        v1 = np.where(dot[:, None] < 0, -v1, v1)
        theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
        t = nlerp_parameter(e, theta)
    else:
        t = e
    pred = v0 + _by_row(t, v0) * (v1 - v0)
    return inside & (_distance_rows(pred, np.take(dense, mid, axis=0), is_quaternion) > 20.0 * tolerance)


def _by_row(t: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``t (M,)`` repeated along the rows of ``like (M, C)``: the same products as ``t[:, None] *``,
    several times faster for small C."""
    return np.repeat(t, like.shape[1]).reshape(like.shape)


def _distance_rows(a: np.ndarray, b: np.ndarray, is_quaternion: bool) -> np.ndarray:
    if is_quaternion:      # (a normalised; einsum: numpy's reductions over 4 components are slow)
        cos = np.abs(np.einsum("ij,ij->i", a, b)) / np.sqrt(np.einsum("ij,ij->i", a, a))
        return np.degrees(2.0 * np.arccos(np.clip(cos, 0.0, 1.0)))
    return np.max(np.abs(a - b), axis=-1)


def _split_segments(key_frames: np.ndarray, controls: np.ndarray, segments: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Split segments (k-1, k] at their middle frame, keeping MMD's easing exactly (de Casteljau).

    Args:
        key_frames: (K,) int key frames; controls: (K, 4) MMD-eased controls (0..1 units);
        segments: (S,) indices k of segments at least two frames long.

    Returns:
        key frames (K + S,) and controls (K + S, 4) with a key in the middle of each segment.
    """
    k = segments
    f0, f1 = key_frames[k - 1], key_frames[k]
    fm = (f0 + f1) // 2
    u = (fm - f0) / (f1 - f0)
    x1, y1, x2, y2 = (controls[k, i] for i in range(4))
    t = bezier_parameter(u.astype(float), x1, x2)[:, None]

    def lerp(a, b):
        return a + t * (b - a)

    p1, p2 = np.stack([x1, y1], -1), np.stack([x2, y2], -1)
    p0, p3 = np.zeros_like(p1), np.ones_like(p1)
    p01, p12, p23 = lerp(p0, p1), lerp(p1, p2), lerp(p2, p3)
    p012, p123 = lerp(p01, p12), lerp(p12, p23)
    m = lerp(p012, p123)

    def unit(a, b, lo, hi):  # control points a, b of a piece from lo to hi, in its own unit square
        span = hi - lo                       # (S, 2); the frame span is never 0
        safe = np.where(np.abs(span) > 1e-12, span, 1.0)
        ca, cb = (a - lo) / safe, (b - lo) / safe
        out = np.stack([ca[:, 0], ca[:, 1], cb[:, 0], cb[:, 1]], -1)
        flat = np.abs(span[:, 1]) <= 1e-12   # the value does not change over this piece: take linear
        out[flat, 1], out[flat, 3] = out[flat, 0], out[flat, 2]
        return out

    left = unit(p01, p012, p0, m)
    right = unit(p123, p23, m, p3)
    ctrl = controls.copy()
    ctrl[k] = right
    # (each middle key goes just before key k: the segments are increasing and disjoint)
    return np.insert(key_frames, k, fm), np.insert(ctrl, k, left, axis=0)


def merged_curves(key_frames: np.ndarray, curves: np.ndarray, out_frames: np.ndarray,
                   linear=None) -> np.ndarray:
    """Curves of ``out_frames`` (a superset of ``key_frames``): an original segment keeps its
    curve, a segment cut by added keys is linear.  ``curves (K, ...)``, returns ``(N, ...)``."""
    linear = LINEAR_CURVE if linear is None else linear
    pos = np.searchsorted(key_frames, out_frames)
    original = (pos < key_frames.shape[0]) & (key_frames[np.minimum(pos, key_frames.shape[0] - 1)] == out_frames)
    out = np.empty((out_frames.shape[0],) + curves.shape[1:], dtype=curves.dtype)
    out[...] = linear
    i = np.flatnonzero(original)
    k = pos[i]
    # the segment ending on original key k survives when the previous written key is key k-1
    keep = (i > 0) & (k > 0)
    keep[keep] &= out_frames[i[keep] - 1] == key_frames[k[keep] - 1]
    out[i[keep]] = curves[k[keep]]
    return out


def sparse_keys(dense: np.ndarray, key_frames: list, controls: list, tolerance: float,
                *, is_quaternion: bool) -> list:
    """Key frames and F-curve controls for G channel groups that reproduce ``dense``.

    Args:
        dense: (G, T, C) values at frames 0..T-1 of each group (quaternions w, x, y, z,
            sign-continuous).
        key_frames: G arrays (K_g,) of candidate key frames (the MMD track's keys) within
            0..T-1, increasing.
        controls: G arrays (K_g, 4): the MMD curve on each candidate key, 0..1 units (bytes / 127).
        tolerance: degrees for quaternions (compared normalised, as Blender shows them),
            else the largest difference per component.
        is_quaternion: whether ``dense`` holds quaternions.

    Returns:
        G pairs ``(frames (N,) int, controls (N, 4))`` of the keys to write (row i shapes the
        segment ending on key i; linear where keyed every frame).  The groups' segments are
        checked in one batch; only groups with misses are worked on one by one.
    """
    G, T = dense.shape[:2]
    still = _holds_still(dense, tolerance, is_quaternion)
    groups = [None if still[g] else _candidates(dense[g], key_frames[g], controls[g], tolerance, is_quaternion)
              for g in range(G)]
    live = [g for g in range(G) if groups[g] is not None]
    out: list = [(np.array([0], dtype=np.int64), LINEAR_CONTROLS[None].copy()) for _ in range(G)]
    if not live:
        return out
    # every group at once, on frames numbered g * T + f (no segment crosses from one group to the next)
    flat = dense.reshape(G * T, -1)
    kf = np.concatenate([groups[g][0] + g * T for g in live])
    ctrl = np.concatenate([groups[g][1] for g in live])
    owner = np.repeat(np.array(live), [groups[g][0].shape[0] for g in live])
    segs = np.flatnonzero(owner[1:] == owner[:-1]) + 1
    # a group whose segments mostly miss at their middle frames plays motion that is not its
    # track's (IK, folded bones): keyed every frame, with no further work
    keys_of = np.bincount(owner, minlength=G)
    middle_miss = _middle_misses(flat, kf, ctrl, segs, tolerance, is_quaternion)
    foreign = (keys_of > 8) & (np.bincount(owner[segs[middle_miss]], minlength=G) > 0.5 * (keys_of - 1))
    own = ~foreign[owner[segs]]
    dense_segs = segs[~own]
    segs, middle_miss = segs[own], middle_miss[own]
    eff, errors = _fitted_errors(flat, kf, ctrl, segs, is_quaternion, ctrl)
    missed = errors > tolerance
    # a segment whose MMD playback misses far at its middle frame plays motion that is not its
    # track's: halves keeping that easing would miss too, so it is keyed every frame at once
    dense_segs = np.union1d(dense_segs, segs[missed & middle_miss]).astype(np.int64)
    bad = segs[missed & ~middle_miss]
    for _ in range(MAX_SPLITS):
        splittable = bad[kf[bad] - kf[bad - 1] >= 2]
        if splittable.shape[0] == 0:
            break
        old_kf = kf
        kf, ctrl = _split_segments(kf, ctrl, splittable)      # (the middle of segment k goes before key k)
        owner = np.insert(owner, splittable, owner[splittable])
        dense_segs = np.searchsorted(kf, old_kf[dense_segs])
        # only the pieces of the split segments change (and can miss now): the segments ending on
        # the middle keys (at splittable + 0, 1, 2, ... now) and on the keys after them
        at_mid = splittable + np.arange(splittable.shape[0])
        segs = np.stack([at_mid, at_mid + 1], axis=1).reshape(-1)
        # the other keys keep their controls (those of segs are set from ctrl by _fitted_errors)
        eff = np.insert(eff, splittable, 0.0, axis=0)
        eff, errors = _fitted_errors(flat, kf, ctrl, segs, is_quaternion, eff)
        bad = segs[errors > tolerance]
    dense_segs = np.union1d(dense_segs, bad).astype(np.int64)
    if dense_segs.shape[0]:
        lengths = kf[dense_segs] - kf[dense_segs - 1]
        first = np.repeat(kf[dense_segs - 1], lengths + 1)
        steps = np.arange(first.shape[0]) - np.repeat(np.cumsum(lengths + 1) - (lengths + 1), lengths + 1)
        new = np.union1d(kf, first + steps).astype(np.int64)
        eff = merged_curves(kf, eff, new, LINEAR_CONTROLS)
        kf = new
    bounds = np.searchsorted(kf, np.arange(G + 1) * T)
    for g in live:
        rows = slice(bounds[g], bounds[g + 1])
        out[g] = (kf[rows] - g * T, eff[rows])
    return out


def _holds_still(dense: np.ndarray, tolerance: float, is_quaternion: bool) -> np.ndarray:
    """(G,) whether each group of ``dense (G, T, C)`` stays within ``tolerance`` of its first frame
    (one key holds it)."""
    if is_quaternion:
        cos = np.abs(np.einsum("gtc,gc->gt", dense, dense[:, 0]))
        return np.degrees(2.0 * np.arccos(np.clip(cos.min(axis=1), 0.0, 1.0))) <= tolerance
    return np.abs(dense - dense[:, :1]).max(axis=(1, 2)) <= tolerance


def _candidates(dense, key_frames, controls, tolerance, is_quaternion):
    """The candidate keys and MMD controls of one group that moves ``(kf, ctrl)``, the ends added
    where the F-curve's hold before its first / after its last key misses."""
    T = dense.shape[0]
    kf = np.asarray(key_frames, dtype=np.int64)
    ctrl = np.asarray(controls, dtype=float)
    first, last = int(kf[0]), int(kf[-1])
    ends = []
    if first > 0 and np.any(_distance(dense[:first], dense[first], is_quaternion) > tolerance):
        ends.append(0)
    if last < T - 1 and np.any(_distance(dense[last + 1:], dense[last], is_quaternion) > tolerance):
        ends.append(T - 1)
    if ends:
        new = np.union1d(kf, ends)
        ctrl = merged_curves(kf, ctrl, new, LINEAR_CONTROLS)
        kf = new
    return kf, ctrl


def _distance(values: np.ndarray, ref: np.ndarray, is_quaternion: bool) -> np.ndarray:
    if is_quaternion:
        # not values @ ref: BLAS' threads cost milliseconds per call on a busy machine
        return np.degrees(2.0 * np.arccos(np.clip(np.abs(np.einsum("ij,j->i", values, ref)), 0.0, 1.0)))
    return np.max(np.abs(values - ref), axis=-1)


def fcurve_keys(data_path: str, group: str, frames: np.ndarray, values: np.ndarray, controls: np.ndarray,
                frame_offset: float, first_index: int = 0) -> list[FCurveKeys]:
    """F-curve keys of the C channels ``values (N, C)`` of ``data_path`` (array indices
    ``first_index`` ... ``first_index + C - 1``), all keyed on
    scene frames ``frame_offset + frames`` with free bezier handles from ``controls (N, 4)`` (0..1
    units; row i shapes the segment ending on key i), as mmd_tools turns VMD curves into handles:
    ``handle_right(i-1) = co(i-1) + (x1, y1) · Δ``, ``handle_left(i) = co(i-1) + (x2, y2) · Δ``;
    straight segments are linear (and a curve with no bezier segment gets Blender's own handles,
    which it never uses; keyed on every frame, it keeps Blender's own interpolation too: bezier
    between frames, the keys' values on them)."""
    n, C = values.shape
    f = frames.astype(float) + frame_offset
    v = values.astype(float)
    c = controls[1:]
    straight = (c[:, 0] == c[:, 1]) & (c[:, 2] == c[:, 3])
    if straight.all():                  # no handle is ever used: let Blender place them
        # a key on every frame: the interpolation never shows at a frame, and Blender's own
        # (bezier, automatic handles) needs no interpolation written
        every_frame = n > 1 and bool(np.all(frames[1:] - frames[:-1] == 1))
        kind = "BEZIER" if every_frame else "LINEAR"
        return [FCurveKeys(data_path, first_index + i, group, f, v[:, i].copy(), kind) for i in range(C)]
    # the interpolation and the handles' frames are the channels' own, the values per channel
    interp = np.full(n, keyframes.INTERPOLATION["LINEAR"], dtype=np.int32)
    interp[:-1] = np.where(straight, keyframes.INTERPOLATION["LINEAR"], keyframes.INTERPOLATION["BEZIER"])
    df = f[1:] - f[:-1]
    hl_f, hr_f = f - 1.0, f + 1.0
    hr_f[:-1] = f[:-1] + c[:, 0] * df
    hl_f[1:] = f[:-1] + c[:, 2] * df
    dv = v[1:] - v[:-1]                                          # (N - 1, C)
    hr_v, hl_v = v.copy(), v.copy()
    hr_v[:-1] = v[:-1] + c[:, 1:2] * dv
    hl_v[1:] = v[:-1] + c[:, 3:4] * dv
    # (frame, value) handle pairs (C, N, 2) of every channel at once
    hl, hr = np.empty((C, n, 2)), np.empty((C, n, 2))
    hl[:, :, 0], hl[:, :, 1] = hl_f, hl_v.T
    hr[:, :, 0], hr[:, :, 1] = hr_f, hr_v.T
    return [FCurveKeys(data_path, first_index + i, group, f, v[:, i].copy(), interp, hl[i], hr[i]) for i in range(C)]


def track_keys(track, T: int) -> tuple[np.ndarray, np.ndarray]:
    """Candidate key frames (K,) within 0..T-1 and their curves (K, 4, 4) of a VMD track (or [0])."""
    if track is None or len(track) == 0:
        return np.array([0]), np.broadcast_to(LINEAR_CURVE, (1, 4, 4)).copy()
    frames = np.asarray(track.frames, dtype=np.int64)
    keep = (frames >= 0) & (frames < T)
    frames, curves = frames[keep], np.asarray(track.interpolation)[keep]
    if frames.shape[0] == 0:
        return np.array([0]), np.broadcast_to(LINEAR_CURVE, (1, 4, 4)).copy()
    return frames, curves


def matching_channels(a: np.ndarray, b: np.ndarray | None) -> list[int]:
    """For each channel of ``a (T, 3)``, the channel of ``b (T, 3)`` that moves with it: the
    one-to-one assignment (a permutation, as a rig's location channels are MMD's axes turned and
    scaled) of the largest summed |correlation|, ties going to a channel's own index (a channel that
    does not move keeps its own).

    Correlation, not covariance: a channel that moves little (the centre's height beside its wide
    steps) would otherwise be matched to the wide channel it partly follows, and the key reduction's
    curves of that channel would miss it at every frame.
    """
    from itertools import permutations

    if b is None:
        return [0, 1, 2]
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    # (3, 3); einsum, not a.T @ b: BLAS wakes its threads, which then spin on the other core
    cov = np.einsum("ti,tj->ij", a, b)
    sa = np.sqrt(np.einsum("ti,ti->i", a, a))
    sb = np.sqrt(np.einsum("ti,ti->i", b, b))
    scale = np.outer(sa, sb)
    corr = np.abs(np.divide(cov, scale, out=np.zeros_like(cov), where=scale > 0))
    best = max(permutations(range(3)), key=lambda p: (sum(corr[m, p[m]] for m in range(3)),
                                                      sum(p[m] == m for m in range(3))))
    return [int(c) for c in best]


def track_fcurves(retarget, channels: dict, tracks: dict, centre_location: np.ndarray, *,
                  frame_offset: float) -> tuple[list, int]:
    """F-curve keys of a retargeted motion: each bone keyed where its role's MMD track is.

    Args:
        retarget: the :class:`.retarget.Retarget` that made ``channels``.
        channels: rig bone -> :class:`.retarget.BoneChannels` at frames 0..T-1 (what MMD plays).
        tracks: role -> :class:`..core.motion.vmd.BoneTrack` whose keys and curves to keep.
        centre_location: (T, 3) the MMD centre position (which MMD channel drives which rig one).
        frame_offset: scene frame of frame 0.

    Returns:
        (F-curve keys, number of keys written).
    """
    bones = list(channels)
    if not bones:
        return [], 0
    curves, n_keys = rotation_fcurves(bones, [channels[b].rotation for b in bones],
                                      [tracks.get(retarget.role_of[b]) for b in bones], frame_offset=frame_offset)
    for bone in bones:
        location = channels[bone].location
        if location is None:
            continue
        role = retarget.role_of[bone]
        more, n = location_fcurves(bone, location, tracks.get(POSE_POSITION_BONE) if role == POSE_POSITION_BONE
                                   else None, centre_location, frame_offset=frame_offset)
        curves += more
        n_keys += n
    return curves, n_keys


def rotation_fcurves(bones: list, rotations: list, tracks: list, *, frame_offset: float) -> tuple[list, int]:
    """F-curve keys of rig ``bones``' rotations (each ``(T, 4)`` x, y, z, w, sign-continuous: what MMD
    plays, at frames 0..T-1), each keyed where its MMD track of ``tracks`` is (None: wherever needed),
    within :data:`ROTATION_TOLERANCE_DEG` (see :func:`sparse_keys`).  Returns (F-curve keys, keys)."""
    T = rotations[0].shape[0]
    rot_dense = np.empty((len(bones), T, 4))                    # w, x, y, z (Blender's order)
    for g, q in enumerate(rotations):    # (by slices: a column index list copies several times slower)
        rot_dense[g, :, 0] = q[:, 3]
        rot_dense[g, :, 1:] = q[:, :3]
    cand = [track_keys(track, T) for track in tracks]
    rot = sparse_keys(rot_dense, [kf for kf, _ in cand], [kc[:, 3].astype(float) / 127.0 for _, kc in cand],
                      ROTATION_TOLERANCE_DEG, is_quaternion=True)
    curves: list[FCurveKeys] = []
    n_keys = 0
    for b, bone in enumerate(bones):
        frames, controls = rot[b]
        curves += fcurve_keys(rotation_path(bone), bone, frames, rot_dense[b, frames], controls, frame_offset)
        n_keys += 4 * frames.shape[0]
    return curves, n_keys


def location_fcurves(bone: str, location: np.ndarray, track, mmd_location: np.ndarray | None, *,
                     frame_offset: float) -> tuple[list, int]:
    """F-curve keys of a rig bone's ``location (T, 3)`` (what MMD plays, at frames 0..T-1) keyed where
    the MMD ``track`` is (None: wherever needed), each rig channel taking the curve of the MMD
    channel of ``mmd_location (T, 3)`` that moves with it (:func:`matching_channels`), within
    :data:`LOCATION_TOLERANCE`.  Returns (F-curve keys, number of keys)."""
    lkf, lkc = track_keys(track, location.shape[0])
    source = matching_channels(location, mmd_location)
    loc = sparse_keys(location.T[:, :, None], [lkf] * 3, [lkc[:, source[c]].astype(float) / 127.0 for c in range(3)],
                      LOCATION_TOLERANCE, is_quaternion=False)
    curves, n_keys = [], 0
    for c in range(3):
        frames, controls = loc[c]
        curves += fcurve_keys(location_path(bone), bone, frames, location[frames, c:c + 1], controls,
                              frame_offset, first_index=c)
        n_keys += frames.shape[0]
    return curves, n_keys
