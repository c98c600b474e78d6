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
  (:func:`.core.keyfit.nlerp_y_controls`), keeping MMD's x handles (the timing);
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

from ..core.curves import bezier_parameter
from ..core.keyfit import bezier_y, nlerp_y_controls
from ..core.skeleton import POSE_POSITION_BONE
from . import keyframes
from .keyframes import FCurveKeys, location_path, rotation_path

#: Largest angle (degrees) between a bone's sparse F-curve rotation and the dense one.
ROTATION_TOLERANCE_DEG = 0.005
#: Largest location difference (Blender units) between a sparse F-curve and the dense values.
LOCATION_TOLERANCE = 1e-5
#: Times a segment the F-curves miss is halved (keeping its easing) before it gets a key per frame.
MAX_SPLITS = 4
LINEAR_CURVE = np.array([20, 20, 107, 107], dtype=np.uint8)
LINEAR_CONTROLS = LINEAR_CURVE / 127.0


def _inner_samples(key_frames: np.ndarray, segs: np.ndarray):
    """Every frame strictly inside segments ``segs (S,)`` (segment k runs from key k-1 to key k).

    Returns (row in segs (M,), frame (M,) int, u (M,)).
    """
    f0, f1 = key_frames[segs - 1], key_frames[segs]
    counts = np.maximum(f1 - f0 - 1, 0)
    row = np.repeat(np.arange(segs.shape[0]), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    frame = f0[row] + 1 + (np.arange(row.shape[0]) - first)
    return row, frame, (frame - f0[row]) / (f1 - f0)[row]


def _segment_errors(dense, key_frames, controls, segs, is_quaternion) -> np.ndarray:
    """Worst error (S,) of the F-curves of segments ``segs`` against ``dense (T, C)``:
    degrees for quaternions (w, x, y, z), the largest component difference otherwise."""
    out = np.zeros(segs.shape[0])
    row, frame, u = _inner_samples(key_frames, segs)
    if row.shape[0] == 0:
        return out
    c = controls[segs[row]]
    t = bezier_y(bezier_parameter(u, c[:, 0], c[:, 2]), c[:, 1], c[:, 3])
    v0, v1 = dense[key_frames[segs - 1]][row], dense[key_frames[segs]][row]
    pred = v0 + t[:, None] * (v1 - v0)
    if is_quaternion:
        pred /= np.linalg.norm(pred, axis=-1, keepdims=True)
        err = np.degrees(2.0 * np.arccos(np.clip(np.abs(np.sum(pred * dense[frame], axis=-1)), 0.0, 1.0)))
    else:
        err = np.max(np.abs(pred - dense[frame]), axis=-1)
    np.maximum.at(out, row, err)
    return out


def _blender_controls(dense, key_frames, controls, is_quaternion) -> np.ndarray:
    """F-curve controls (K, 4) from MMD controls: rotation y handles refitted to Blender's nlerp."""
    out = np.asarray(controls, dtype=float).copy()
    if not is_quaternion or key_frames.shape[0] < 2:
        return out
    q = dense[key_frames]
    theta = np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=-1)), 0.0, 1.0))
    y, _ = nlerp_y_controls(np.diff(key_frames), theta, out[1:])
    out[1:, 1], out[1:, 3] = y[:, 0], y[:, 1]
    return out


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
    frames = np.concatenate([key_frames, fm])
    ctrl = controls.copy()
    ctrl[k] = right
    ctrl = np.concatenate([ctrl, left])
    order = np.argsort(frames, kind="stable")
    return frames[order], ctrl[order]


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


def sparse_keys(dense: np.ndarray, key_frames: np.ndarray, controls: np.ndarray, tolerance: float,
                *, is_quaternion: bool) -> tuple[np.ndarray, np.ndarray]:
    """Key frames and F-curve controls for one channel group that reproduce ``dense``.

    Args:
        dense: (T, C) values at frames 0..T-1 (quaternions w, x, y, z, sign-continuous).
        key_frames: (K,) candidate key frames (the MMD track's keys) within 0..T-1, increasing.
        controls: (K, 4) the MMD curve on each candidate key, 0..1 units (bytes / 127).
        tolerance: degrees for quaternions (compared normalised, as Blender shows them),
            else the largest difference per component.
        is_quaternion: whether ``dense`` holds quaternions.

    Returns:
        frames (N,) int of the keys to write and their controls (N, 4) (row i shapes the
        segment ending on key i; linear where keyed every frame).
    """
    T = dense.shape[0]
    hold = (np.degrees(2.0 * np.arccos(np.clip(np.abs(dense @ dense[0]), 0.0, 1.0))) if is_quaternion
            else np.max(np.abs(dense - dense[:1]), axis=-1))
    if np.all(hold <= tolerance):                         # constant: one key holds it
        return np.array([0], dtype=np.int64), LINEAR_CONTROLS[None].copy()
    kf = np.asarray(key_frames, dtype=np.int64)
    ctrl = np.asarray(controls, dtype=float)
    # the F-curve holds before its first and after its last key: add the ends where that misses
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
    K = kf.shape[0]
    eff = _blender_controls(dense, kf, ctrl, is_quaternion)
    segs = np.arange(1, K)
    bad = segs[_segment_errors(dense, kf, eff, segs, is_quaternion) > tolerance]
    if K > 8 and bad.shape[0] > 0.5 * (K - 1):
        splits = 0       # most segments miss: the motion is not this track's (IK, folded bones)
    else:
        splits = MAX_SPLITS
    for _ in range(splits):
        splittable = bad[kf[bad] - kf[bad - 1] >= 2]
        if splittable.shape[0] == 0:
            break
        mids = (kf[splittable - 1] + kf[splittable]) // 2
        kf, ctrl = _split_segments(kf, ctrl, splittable)
        eff = _blender_controls(dense, kf, ctrl, is_quaternion)
        # only the pieces of the split segments can miss now
        segs = 1 + np.flatnonzero(np.isin(kf[1:], mids) | np.isin(kf[:-1], mids))
        bad = segs[_segment_errors(dense, kf, eff, segs, is_quaternion) > tolerance]
    if bad.shape[0] == 0:
        return kf, eff
    dense_mask = np.zeros(T, dtype=bool)
    for s in bad:
        dense_mask[int(kf[s - 1]):int(kf[s]) + 1] = True
    out_frames = np.union1d(kf, np.flatnonzero(dense_mask)).astype(np.int64)
    return out_frames, merged_curves(kf, eff, out_frames, LINEAR_CONTROLS)


def _distance(values: np.ndarray, ref: np.ndarray, is_quaternion: bool) -> np.ndarray:
    if is_quaternion:
        return np.degrees(2.0 * np.arccos(np.clip(np.abs(values @ ref), 0.0, 1.0)))
    return np.max(np.abs(values - ref), axis=-1)


def fcurve_keys(data_path: str, index: int, group: str, frames: np.ndarray, values: np.ndarray,
                controls: np.ndarray, frame_offset: float) -> FCurveKeys:
    """F-curve keys on scene frames ``frame_offset + frames`` with free bezier handles from
    ``controls (N, 4)`` (0..1 units; row i shapes the segment ending on key i), as mmd_tools turns
    VMD curves into handles: ``handle_right(i-1) = co(i-1) + (x1, y1) · Δ``,
    ``handle_left(i) = co(i-1) + (x2, y2) · Δ``; straight segments are linear."""
    n = frames.shape[0]
    f = frames.astype(float) + frame_offset
    v = values.astype(float)
    hl = np.stack([f - 1.0, v], axis=-1)
    hr = np.stack([f + 1.0, v], axis=-1)
    interp = np.full(n, keyframes.INTERPOLATION["LINEAR"], dtype=np.int32)
    if n > 1:
        df = f[1:] - f[:-1]
        dv = v[1:] - v[:-1]
        c = controls[1:]
        hr[:-1, 0] = f[:-1] + c[:, 0] * df
        hr[:-1, 1] = v[:-1] + c[:, 1] * dv
        hl[1:, 0] = f[:-1] + c[:, 2] * df
        hl[1:, 1] = v[:-1] + c[:, 3] * dv
        straight = (c[:, 0] == c[:, 1]) & (c[:, 2] == c[:, 3])
        interp[:-1] = np.where(straight, keyframes.INTERPOLATION["LINEAR"], keyframes.INTERPOLATION["BEZIER"])
    return FCurveKeys(data_path, index, group, f, v, interp, hl, hr)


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
    """For each channel of ``a (T, 3)``, the channel of ``b (T, 3)`` that moves with it most."""
    if b is None:
        return [0, 1, 2]
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    cov = np.abs(a.T @ b)   # (3, 3)
    return [int(np.argmax(cov[m])) if np.any(cov[m] > 0) else m for m in range(3)]


def track_fcurves(retarget, channels: dict, tracks: dict, centre_location: np.ndarray, *,
                  frame_offset: float) -> tuple[list, int]:
    """F-curve keys of a retargeted motion: each bone keyed where its role's MMD track is.

    Args:
        retarget: the :class:`.retarget.Retarget` that made ``channels``.
        channels: rig bone -> :class:`.retarget.BoneChannels` at frames 0..T-1 (what MMD plays).
        tracks: role -> :class:`..core.vmd.BoneTrack` whose keys and curves to keep.
        centre_location: (T, 3) the MMD centre position (which MMD channel drives which rig one).
        frame_offset: scene frame of frame 0.

    Returns:
        (F-curve keys, number of keys written).
    """
    curves: list[FCurveKeys] = []
    n_keys = 0
    for bone, ch in channels.items():
        T = ch.rotation.shape[0]
        role = retarget.role_of[bone]
        kf, kc = track_keys(tracks.get(role), T)
        kc = kc.astype(float) / 127.0
        wxyz = ch.rotation[:, [3, 0, 1, 2]]
        rf, rc = sparse_keys(wxyz, kf, kc[:, 3], ROTATION_TOLERANCE_DEG, is_quaternion=True)
        for c in range(4):
            curves.append(fcurve_keys(rotation_path(bone), c, bone, rf, wxyz[rf, c], rc, frame_offset))
        n_keys += 4 * rf.shape[0]
        if ch.location is not None:
            lkf, lkc = track_keys(tracks.get(POSE_POSITION_BONE) if role == POSE_POSITION_BONE else None, T)
            lkc = lkc.astype(float) / 127.0
            source = matching_channels(ch.location, centre_location)
            for c in range(3):
                f, cv = sparse_keys(ch.location[:, c:c + 1], lkf, lkc[:, source[c]], LOCATION_TOLERANCE,
                                    is_quaternion=False)
                curves.append(fcurve_keys(location_path(bone), c, bone, f, ch.location[f, c], cv, frame_offset))
                n_keys += f.shape[0]
    return curves, n_keys
