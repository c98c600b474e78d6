# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD's keyframe interpolation: sample bone tracks at any (fractional) frame.

Between key k-1 and key k, MMD eases each channel (X, Y, Z location and the
rotation) with the cubic bezier stored on key k: control points (x1, y1) and
(x2, y2) on a 0..127 grid scaled to [0, 1], end points (0, 0) and (1, 1).  For
the linear progress ``u`` through the segment it solves ``Bx(s) = u`` and takes
``By(s)``; locations move linearly with that eased parameter and the rotation is
slerped with it (exactly :func:`.quat.slerp`: shorter arc, normalised lerp where
the two keys nearly coincide; its angle is set up once per segment here, and a
test checks the two agree).  Before the first key and after the last the track
holds; a single key is constant.  Returned quaternions are unit but their signs
follow the keys (use :func:`.quat.make_continuous` over time before blending).

Everything is vectorised over frames and over bones: :func:`sample_tracks` takes
a list of :class:`.vmd.BoneTrack` (or None for a bone without keys, which stays
at rest: zero offset, identity rotation).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from . import quat

__all__ = ["bezier_ease", "bezier_parameter", "sample_track", "sample_tracks", "sample_tracks_by_bone",
           "sample_tracks_cm",
           "sample_morph_track"]

_S_TOL = 1e-12        # Newton/bisection stop: step or bracket below this (|error in y| << 1e-7)
_MAX_ITER = 100
_UNMASKED_STEPS = 12  # Newton steps taken by every sample until few are left, who go on alone


def bezier_ease(u: np.ndarray, control: np.ndarray) -> np.ndarray:
    """MMD's eased parameter ``(...)`` for linear progress ``u (...)`` in [0, 1].

    ``control (..., 4)``: x1, y1, x2, y2 on MMD's 0..127 grid (values outside are
    clipped to it; broadcast against ``u``).  Solves ``Bx(s) = u`` with
    :func:`bezier_parameter` and returns ``By(s)``, accurate to well below 1e-7.
    Curves with x1 == y1 and x2 == y2 (such as the default 20, 20, 107, 107) are
    the identity exactly.
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    c = np.clip(np.asarray(control, dtype=float), 0.0, 127.0) / 127.0
    shape = np.broadcast_shapes(u.shape, c.shape[:-1])
    u = np.broadcast_to(u, shape)
    c = np.broadcast_to(c, shape + (4,))
    out = np.array(u, dtype=float)
    curved = (c[..., 0] != c[..., 1]) | (c[..., 2] != c[..., 3])
    if np.any(curved):
        cc = c[curved]
        s = bezier_parameter(u[curved], cc[:, 0], cc[:, 2])
        ay, by, cy = _bezier_coefficients(cc[:, 1], cc[:, 3])
        out[curved] = ((ay * s + by) * s + cy) * s
    return out


def bezier_parameter(u: np.ndarray, x1: np.ndarray, x2: np.ndarray, start: np.ndarray | None = None
                     ) -> np.ndarray:
    """The curve parameter ``s (...)`` at which an MMD bezier's x reaches ``u (...)``.

    The curve runs from (0, 0) to (1, 1) with control x values ``x1`` and ``x2`` in
    unit-square units (MMD's bytes / 127, or a Blender handle's share of its
    segment), so ``Bx(s) = 3 (1-s)² s x1 + 3 (1-s) s² x2 + s³``; the curve's y at
    ``u`` is then ``By(s)`` with the y controls (:func:`bezier_ease` does that for
    MMD's bytes).  ``u``, ``x1`` and ``x2`` broadcast together; ``u`` is clipped to
    [0, 1] and the controls to [0, 1], where Bx is monotone.  Solved by Newton's
    method safeguarded by bisection, until the step or the bracket is below 1e-12
    (``Bx(s)`` within 1e-11 of ``u``); ``x1 = 1/3, x2 = 2/3`` gives ``s = u`` exactly.
    ``start`` (broadcast like ``u``): a first guess of s (e.g. the solution for nearby
    controls), which saves steps; by default s = u.
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    x1 = np.clip(np.asarray(x1, dtype=float), 0.0, 1.0)
    x2 = np.clip(np.asarray(x2, dtype=float), 0.0, 1.0)
    shape = np.broadcast_shapes(u.shape, x1.shape, x2.shape)
    flat = [np.broadcast_to(a, shape).reshape(-1) for a in (u, x1, x2)]
    if start is not None:
        start = np.clip(np.broadcast_to(np.asarray(start, dtype=float), shape).reshape(-1), 0.0, 1.0)
    return _solve_parameter(*flat, start=start).reshape(shape)


def _bezier_coefficients(p1: np.ndarray, p2: np.ndarray):
    """``B(s) = a s³ + b s² + c s`` for control values p1, p2 (ends 0 and 1)."""
    return 1.0 + 3.0 * p1 - 3.0 * p2, 3.0 * p2 - 6.0 * p1, 3.0 * p1


def _solve_parameter(x: np.ndarray, x1: np.ndarray, x2: np.ndarray, start: np.ndarray | None = None
                     ) -> np.ndarray:
    """s in [0, 1] where Bx(s) = x, all arrays ``(N,)`` (controls in [0, 1]), from ``start`` (or x).

    A few safeguarded Newton steps on every sample at once (no indexing: most
    samples converge in these), then the samples still moving go on alone.
    """
    ax, bx, cx = _bezier_coefficients(x1, x2)
    a3, b2 = 3.0 * ax, 2.0 * bx             # (3.0 * ax * s is (3.0 * ax) * s: the same products)
    n = x.shape[0]
    s = x.copy() if start is None else start.copy()
    lo = np.zeros_like(s)
    hi = np.ones_like(s)
    done = np.zeros(n, dtype=bool)
    # the steps below write into these (the same operations in the same order as
    # f = ((ax s + bx) s + cx) s - x, d = (3 ax s + 2 bx) s + cx, s_new = s - f / d, ...)
    f, d, s_new, w = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    m, m2, fin = np.empty(n, dtype=bool), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
    mul, sub = np.multiply, np.subtract
    with np.errstate(divide="ignore", invalid="ignore"):
        for step in range(_UNMASKED_STEPS):
            # the masked loop's update on every sample; finished samples keep their value, so
            # a sample's result never depends on the others solved with it
            mul(ax, s, out=f)
            f += bx
            f *= s
            f += cx
            f *= s
            f -= x
            np.copyto(lo, s, where=np.less(f, 0.0, out=m))
            np.copyto(hi, s, where=np.greater(f, 0.0, out=m))
            mul(a3, s, out=d)
            d += b2
            d *= s
            d += cx
            sub(s, np.divide(f, d, out=s_new), out=s_new)
            np.greater(d, 1e-12, out=m)                               # NaN counts as bad
            m &= np.greater_equal(s_new, lo, out=m2)
            m &= np.less_equal(s_new, hi, out=m2)
            np.copyto(s_new, mul(np.add(lo, hi, out=w), 0.5, out=w), where=np.logical_not(m, out=m))
            np.equal(f, 0.0, out=fin)
            np.copyto(s_new, s, where=np.logical_or(done, fin, out=m))
            fin |= np.less(np.abs(sub(s_new, s, out=w), out=w), _S_TOL, out=m)
            fin |= np.less(sub(hi, lo, out=w), _S_TOL, out=m)
            done |= fin
            s, s_new = s_new, s
            if (n - np.count_nonzero(done)) * 64 < n:
                break
    active = np.flatnonzero(~done)
    return _solve_masked(x, ax, bx, cx, s, lo, hi, active)


def _solve_masked(x, ax, bx, cx, s, lo, hi, active) -> np.ndarray:
    """Newton with bisection for the samples ``active`` until step or bracket < 1e-12
    (on compacted copies, written back as each sample finishes)."""
    sa, xa, a, b, c = s[active], x[active], ax[active], bx[active], cx[active]
    lo_a, hi_a = lo[active], hi[active]
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(_MAX_ITER):
            if active.shape[0] == 0:
                break
            f = ((a * sa + b) * sa + c) * sa - xa
            lo_a = np.where(f < 0.0, sa, lo_a)
            hi_a = np.where(f > 0.0, sa, hi_a)
            d = (3.0 * a * sa + 2.0 * b) * sa + c
            newton = sa - f / d
            ok = (d > 1e-12) & (newton >= lo_a) & (newton <= hi_a)
            s_new = np.where(ok, newton, 0.5 * (lo_a + hi_a))
            s_new = np.where(f == 0.0, sa, s_new)
            done = (f == 0.0) | (np.abs(s_new - sa) < _S_TOL) | (hi_a - lo_a < _S_TOL)
            s[active[done]] = s_new[done]
            keep = ~done
            active, sa, xa, a, b, c = active[keep], s_new[keep], xa[keep], a[keep], b[keep], c[keep]
            lo_a, hi_a = lo_a[keep], hi_a[keep]
    if active.shape[0]:
        s[active] = sa
    return s


def sample_track(track, frames) -> tuple[np.ndarray, np.ndarray]:
    """Sample one bone track at ``frames (T,)`` (float VMD frames).

    Returns ``locations (T, 3)`` and unit ``rotations (T, 4)`` (x, y, z, w).
    """
    loc, rot = sample_tracks([track], frames)
    return loc[:, 0], rot[:, 0]


def sample_tracks(tracks: Sequence, frames) -> tuple[np.ndarray, np.ndarray]:
    """Sample many bone tracks at the same ``frames (T,)``.

    ``tracks``: B items, each a :class:`.vmd.BoneTrack` (keys sorted by frame,
    one per frame, as ``VmdMotion.bone_tracks()`` gives) or None.  Returns
    ``locations (T, B, 3)`` and unit ``rotations (T, B, 4)``; a bone with no keys
    gets zeros and the identity.  (:func:`sample_tracks_by_bone` gives them bone-major.)
    """
    loc, rot = sample_tracks_by_bone(tracks, frames)
    return loc.transpose(1, 0, 2), rot.transpose(1, 0, 2)


def sample_tracks_by_bone(tracks: Sequence, frames, located=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_tracks` bone-major: ``locations (B, T, 3)`` and ``rotations (B, T, 4)``.

    ``located (B,)`` bool: the bones whose locations are sampled (the others get zeros,
    with no work spent on them); all when None.  Every sample is computed on its own, so
    its value does not depend on which other bones or frames are sampled with it.
    """
    loc, rot = sample_tracks_cm(tracks, frames, located)
    return np.ascontiguousarray(loc.transpose(1, 2, 0)), np.ascontiguousarray(rot.transpose(1, 2, 0))


def sample_tracks_cm(tracks: Sequence, frames, located=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_tracks_by_bone` component-major, as the bake works: ``locations (3, B, T)``
    and ``rotations (4, B, T)``, each component contiguous (the same values, written in place:
    no (B, T, 4) copy to transpose)."""
    frames = np.asarray(frames, dtype=float).reshape(-1)
    t_count, b_count = frames.shape[0], len(tracks)
    present = [b for b, t in enumerate(tracks) if t is not None and len(t) > 0]
    loc = np.zeros((3, b_count, t_count))
    if not present or t_count == 0:
        rot = np.zeros((4, b_count, t_count))
        rot[3] = 1.0
        return loc, rot
    key_frames = [np.asarray(tracks[b].frames, dtype=float).reshape(-1) for b in present]
    sizes = np.array([k.shape[0] for k in key_frames])
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    all_frames = np.concatenate(key_frames)
    all_loc = np.concatenate([np.asarray(tracks[b].locations, dtype=float).reshape(-1, 3) for b in present])
    all_rot = quat.normalize(np.concatenate([np.asarray(tracks[b].rotations, dtype=float).reshape(-1, 4)
                                             for b in present]))
    all_curves = np.concatenate([np.asarray(tracks[b].interpolation).reshape(-1, 4, 4) for b in present])

    seg = _segments(all_frames, all_loc, all_rot, all_curves, offsets)

    # Bracketing keys of every (bone, frame) sample, flattened to (B * T,); a bone without keys
    # points at an extra rest key (zero location, identity) past the others.
    rest = all_frames.shape[0]
    loc_cm = np.ascontiguousarray(np.concatenate([all_loc, np.zeros((1, 3))]).T)          # (3, N + 1)
    rot_cm = np.ascontiguousarray(np.concatenate([all_rot, quat.identity((1,))]).T)       # (4, N + 1)
    lo = np.full((b_count, t_count), rest, dtype=np.int64)
    hi = lo.copy()
    for j, (b, kf) in enumerate(zip(present, key_frames)):
        after = np.searchsorted(kf, frames, side="right")      # keys at or before each frame
        last = kf.shape[0] - 1
        hi[b] = offsets[j] + np.minimum(after, last)
        lo[b] = offsets[j] + np.clip(after - 1, 0, last)
    lo, hi = lo.reshape(-1), hi.reshape(-1)
    rot = np.empty((4, b_count * t_count))
    for c in range(4):                                      # holds and the keys themselves
        np.take(rot_cm[c], lo, out=rot[c], mode="clip")     # (indices in range: "clip" skips a buffer)
    inside = np.flatnonzero(hi != lo)          # samples strictly inside segment (hi - 1 -> hi)
    end = hi[inside]
    del hi
    u = (frames[inside % t_count] - seg.start[end]) / seg.span[end]
    # The locations first (a few bones), then the rotations, each temporary freed when done:
    # the peak memory stays near the outputs' (fewer fresh pages to fault in).
    wanted = np.ones(b_count, dtype=bool) if located is None else np.asarray(located, dtype=bool).copy()
    wanted &= np.isin(np.arange(b_count), present)
    if wanted.any():
        rows = np.flatnonzero(wanted)
        samples = (rows[:, None] * t_count + np.arange(t_count)).reshape(-1)
        inside_loc = np.flatnonzero(wanted[inside // t_count])
        k = end[inside_loc]
        at = np.searchsorted(samples, inside[inside_loc])
        eased = _eased(u[inside_loc], k, seg, all_curves, (0, 1, 2)) if inside_loc.shape[0] else None
        for c in range(3):
            values = np.take(loc_cm[c], lo[samples])
            if eased is not None:
                values[at] += np.take(seg.d_loc[:, c], k) * eased[:, c]
            loc[c, rows] = values.reshape(rows.shape[0], t_count)
    del lo
    turn = np.flatnonzero(seg.turning[end])
    if turn.shape[0]:
        k = end[turn]
        at = inside[turn]
        del inside, end
        t = _eased(u[turn], k, seg, all_curves, 3)
        del u, turn
        for c, value in enumerate(_slerp_segments(seg, k, t)):
            rot[c, at] = value
    return loc, rot.reshape(4, b_count, t_count)


def _eased(u: np.ndarray, k: np.ndarray, seg: "_Segments", curves: np.ndarray, channel) -> np.ndarray:
    """Eased parameters (M,) of channel ``channel`` for samples at linear progress ``u (M,)``
    inside the segments ending on keys ``k (M,)`` (the progress itself where the curve is straight);
    (M, C) for a tuple of C channels, solved in one batch."""
    channels = (channel,) if np.ndim(channel) == 0 else tuple(channel)
    eased = np.repeat(u, len(channels)).reshape(-1, len(channels))
    needs = seg.needs_ease[k][:, channels]                              # (M, C)
    rows, cols = np.nonzero(needs)
    if rows.shape[0]:
        eased[rows, cols] = bezier_ease(u[rows], curves[k[rows], np.asarray(channels)[cols]])
    return eased[:, 0] if np.ndim(channel) == 0 else eased


class _Segments:
    """Per-key data of the segment ending at each key (keys concatenated over bones, ``(N, ...)``).

    The first key of a bone ends an empty segment (span 0, no change).
    """

    def __init__(self, start, span, d_loc, needs_ease, turning, r_from, r_to, theta, inv_sin, near):
        self.start, self.span, self.d_loc, self.needs_ease = start, span, d_loc, needs_ease
        self.turning, self.r_from, self.r_to, self.theta, self.inv_sin, self.near = (
            turning, r_from, r_to, theta, inv_sin, near)
        self.r_from_cm, self.r_to_cm = np.ascontiguousarray(r_from.T), np.ascontiguousarray(r_to.T)   # (4, N)


def _segments(frames, loc, rot, interpolation, offsets) -> _Segments:
    prev = np.arange(frames.shape[0]) - 1
    prev[offsets] = offsets
    d_loc = loc - loc[prev]
    r_from = rot[prev]
    turning = np.any(rot != r_from, axis=-1)
    c = interpolation.astype(np.int16)
    straight = (c[..., 0] == c[..., 1]) & (c[..., 2] == c[..., 3])     # eased = u exactly
    needs_ease = np.concatenate([d_loc != 0.0, turning[:, None]], axis=1) & ~straight
    # slerp set-up per segment, exactly as quat.slerp does it per sample: shorter arc,
    # normalised lerp where the two rotations nearly coincide
    r_to = quat.align_to(rot, r_from)
    theta = np.arccos(np.clip(np.sum(r_from * r_to, axis=-1), -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    inv_sin = np.where(near, 0.0, 1.0 / np.where(near, 1.0, sin_t))
    return _Segments(frames[prev], frames - frames[prev], d_loc, needs_ease, turning, r_from, r_to, theta,
                     inv_sin, near)


def _slerp_segments(seg: _Segments, k: np.ndarray, t: np.ndarray) -> tuple:
    """``quat.slerp(rot[k - 1], rot[k], t)`` for segment ends ``k (M,)``, with per-segment set-up:
    its x, y, z, w components, each (M,)."""
    # (in place, the same operations in the same order as
    #  wa = where(near, 1 - t, sin((1 - t) theta) inv_sin), wb = where(near, t, sin(t theta) inv_sin),
    #  x = wa a + wb b, ..., n = sqrt(x x + y y + z z + w w), x / n: the same bits, fewer temporaries)
    theta = seg.theta[k]
    one_minus = 1.0 - t
    wa = one_minus * theta
    np.sin(wa, out=wa)
    wb = t * theta
    np.sin(wb, out=wb)
    del theta
    inv_sin = seg.inv_sin[k]
    wa *= inv_sin
    wb *= inv_sin
    del inv_sin
    near = seg.near[k]
    np.copyto(wa, one_minus, where=near)
    np.copyto(wb, t, where=near)
    del near, one_minus
    parts = []
    for a, b in zip(seg.r_from_cm, seg.r_to_cm):       # component by component: contiguous
        part = np.take(a, k)
        part *= wa
        other = np.take(b, k)
        other *= wb
        part += other
        parts.append(part)
    del wa, wb, other
    n = parts[0] * parts[0]
    for part in parts[1:]:
        square = part * part
        n += square
    np.sqrt(n, out=n)                                                   # = np.linalg.norm, bit for bit
    for part in parts:
        part /= n
    return tuple(parts)


def sample_morph_track(track, frames) -> np.ndarray:
    """Morph weights ``(T,)`` at ``frames (T,)``: linear between keys (as MMD), held at the ends."""
    frames = np.asarray(frames, dtype=float).reshape(-1)
    if track is None or len(track) == 0:
        return np.zeros(frames.shape[0])
    return np.interp(frames, np.asarray(track.frames, dtype=float), np.asarray(track.weights, dtype=float))
