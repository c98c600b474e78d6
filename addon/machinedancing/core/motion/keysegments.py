# SPDX-License-Identifier: GPL-3.0-or-later
"""Whether one MMD bezier segment can play a stretch of dense motion back within tolerances.

A segment of a track from key a to key c (indices into the dense samples) is
*feasible* when one curve per channel keeps MMD's playback (:mod:`.curves`:
positions eased linearly, rotations slerped with the eased parameter) within
:class:`Tolerance` of the dense motion at every frame between: each rotation
within ``rotation_deg`` (the angle between the two rotations), each position
within ``position`` (Euclidean distance).  With ``blender_deg`` set, a rotation
segment must also be one that Blender's component-wise quaternion F-curves follow
within that angle (handles from :func:`.keyfit.nlerp_y_controls`), so the same
keys serve MMD and Blender.

Rotation: the slerp from q_a to q_c traces one great circle; each frame's q_j
lies at angle arccos r_j off that circle, at arc parameter e_j, so the eased
parameter E must satisfy ``r_j cos(θ (E - e_j)) >= cos(tol / 2)``: a band around
e_j.  The bezier's E is monotone from 0 to 1, so a cheap test (every r_j large
enough, some monotone path inside the bands) rejects most infeasible segments
before :func:`.keyfit.fit_y_only` and then :func:`.keyfit.fit_ease` fit the curve.
Position: per channel ``E ≈ (p_j - p_a) / Δ``.

:class:`SegmentEvaluator` holds every track's samples and evaluates batches of
segments ``(track, a, c)`` at once; it remembers the curves of every feasible
segment it met, so a caller never evaluates a chosen segment twice.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat
from .keyfit import chord_start, fit_ease, fit_y_only, nlerp_y_controls

__all__ = ["Tolerance", "TrackSamples", "SegmentEvaluator", "Evaluation", "LINEAR_CURVE_BYTES",
           "BLENDER_SAFE_TURN_DEG", "offset_key_rotations", "KEY_OFFSET"]

LINEAR_CURVE_BYTES = np.array([20, 20, 107, 107], dtype=np.uint8)
_LINEAR = LINEAR_CURVE_BYTES
#: A turn this small (degrees) is followed by Blender's component-wise F-curves within 0.002°
#: whatever its MMD curve (the error grows as the turn cubed; tests/core/motion/test_keyfit.py checks).
BLENDER_SAFE_TURN_DEG = 10.0
#: Fits missing their tolerance by less than this factor (least squares over the samples) get
#: more Levenberg-Marquardt steps; farther misses are split anyway.
NEAR_MISS = 2.0
#: A rotation key may sit this share of the rotation tolerance off the dense rotation (see
#: :func:`offset_key_rotations`).
KEY_OFFSET = 0.9
#: Frames either side over which :func:`offset_key_rotations` measures how a bone's path bends.
BEND_LAG = 2


@dataclass(frozen=True)
class Tolerance:
    """How far a reduced dance may be from the dense one, at every frame.

    Attributes:
        rotation_deg: largest angle between a bone's reduced and dense rotation (degrees).
        position: largest distance between a bone's reduced and dense position (the
            track's units: MMD units for a VMD).
        blender_deg: if not None, also the largest angle between MMD's slerp of a segment and
            Blender's component-wise F-curves of the same keys (handles from the MMD curve).
    """

    rotation_deg: float = 1.0
    position: float = 0.02
    blender_deg: float | None = None

    def __post_init__(self):
        for name in ("rotation_deg", "position"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"tolerance {name} must be a positive number, got {value}")


@dataclass
class TrackSamples:
    """A bone's dense motion: ``rotations (T, 4)`` and/or ``locations (T, 3)`` (None when not keyed)."""

    name: str
    rotations: np.ndarray | None = None
    locations: np.ndarray | None = None


class SegmentEvaluator:
    """Every track's dense samples, stacked (``rot (R, T, 4)`` sign-continuous, ``loc (P, T, 3)``),
    the tolerance, and the feasible segments met so far."""

    def __init__(self, tracks: list[TrackSamples], tolerance: Tolerance):
        self.T: int = 0
        rot_list, loc_list = [], []
        self.rot_of = np.full(len(tracks), -1)
        self.loc_of = np.full(len(tracks), -1)
        for b, t in enumerate(tracks):
            for arr, store, index in ((t.rotations, rot_list, self.rot_of), (t.locations, loc_list, self.loc_of)):
                if arr is None:
                    continue
                arr = np.asarray(arr, dtype=float)
                if not self.T:
                    self.T = arr.shape[0]
                if arr.shape[0] != self.T:
                    raise ValueError("every track needs the same number of samples")
                index[b] = len(store)
                store.append(arr)
        if not self.T:
            raise ValueError("no track has rotations or locations (or they have no samples)")
        self.rot = (quat.make_continuous(quat.normalize(np.stack(rot_list)), axis=1)
                    if rot_list else np.zeros((0, self.T, 4)))
        self.loc = np.stack(loc_list) if loc_list else np.zeros((0, self.T, 3))
        self.rot_flat = self.rot.reshape(-1, 4)           # track r's frame f at r * T + f
        # the value a rotation key on each frame takes (the dense one, moved off a bending path)
        self.key_rot = offset_key_rotations(self.rot, KEY_OFFSET * np.radians(tolerance.rotation_deg))
        self.tol = tolerance
        self.feasible: list = []          # (codes, curves, rot_err, loc_err) of every feasible segment met
        self.cos_half = float(np.cos(np.radians(tolerance.rotation_deg) / 2.0))
        self.blender_rad = None if tolerance.blender_deg is None else float(np.radians(tolerance.blender_deg))
        # turns (quaternion-space angle) below this need no Blender check: see BLENDER_SAFE_TURN_DEG
        self.blender_safe_theta = (0.0 if self.blender_rad is None else
                                   0.5 * np.radians(BLENDER_SAFE_TURN_DEG) * np.cbrt(tolerance.blender_deg / 0.002))

    def code(self, bone, a, c) -> np.ndarray:
        """One int64 per segment (bone, a, c)."""
        return (np.asarray(bone, dtype=np.int64) * self.T + a) * self.T + c

    def remember(self, bone, a, c, ev) -> None:
        ok = ev.ok
        self.feasible.append((self.code(bone[ok], a[ok], c[ok]), ev.curves[ok], ev.rot_err[ok], ev.loc_err[ok]))

    def recall(self, bone, a, c):
        """(curves (S, 4, 4), rot_err (S,), loc_err (S,)) of segments evaluated feasible before."""
        codes = np.concatenate([f[0] for f in self.feasible])
        uniq, first = np.unique(codes, return_index=True)
        want = self.code(bone, a, c)
        pos = np.searchsorted(uniq, want)
        if np.any(pos >= uniq.shape[0]) or np.any(uniq[np.minimum(pos, uniq.shape[0] - 1)] != want):
            raise AssertionError("a final segment was never found feasible")
        i = first[pos]
        return (np.concatenate([f[1] for f in self.feasible])[i], np.concatenate([f[2] for f in self.feasible])[i],
                np.concatenate([f[3] for f in self.feasible])[i])


def offset_key_rotations(rot: np.ndarray, limit_rad: float, lag: int = BEND_LAG) -> np.ndarray:
    """Key values ``(R, T, 4)`` for dense rotations ``rot (R, T, 4)`` (sign-continuous, unit).

    A slerp between two keys on a bending path cuts the bend: the frames between lie outside
    the great circle, most of all in the middle.  A key moved outwards (against the bend, by
    half the bend's sagitta over ``lag`` frames either side, at most ``limit_rad`` of rotation)
    takes the circle through the middle of the bend, so the segments either side of it may be
    longer within the same tolerance (the key frame itself is then ``limit_rad`` off at most).
    Only smooth bends move a key: the sagitta of a smooth bend grows as the square of the span
    (4 times from ``lag / 2`` frames to ``lag``), that of a corner (two straight moves meeting,
    as between an MMD motion's keys) only in proportion (2 times), and keys on corners stay.
    The first and last ``lag`` frames keep their dense values.
    """
    out = rot.copy()
    T = rot.shape[1]
    if T <= 2 * lag or limit_rad <= 0.0:
        return out
    q = rot[:, lag:T - lag]
    along = rot[:, 2 * lag:] - rot[:, :T - 2 * lag]
    along -= np.sum(along * q, axis=-1, keepdims=True) * q
    along /= np.maximum(np.linalg.norm(along, axis=-1, keepdims=True), 1e-12)

    def bend(k):              # (R, T - 2 lag, 4) from q towards the middle of the chord over ±k frames
        b = rot[:, lag - k:T - lag - k] + rot[:, lag + k:T - lag + k]      # never 0: signs are continuous
        b /= np.sqrt(np.einsum("rti,rti->rt", b, b))[..., None]
        b -= q
        return b - np.sum(b * q, axis=-1, keepdims=True) * q - np.sum(b * along, axis=-1, keepdims=True) * along

    full = bend(lag)
    size = np.linalg.norm(full, axis=-1, keepdims=True)     # about half the sagitta's rotation angle
    half_size = np.linalg.norm(bend(max(lag // 2, 1)), axis=-1, keepdims=True)
    growth = size / np.maximum(half_size, 1e-12) * (max(lag // 2, 1) / lag) ** 2 * 4.0   # 4 smooth, 2 corner
    smooth = np.clip(growth - 2.5, 0.0, 1.0)
    half_shift = 0.5 * smooth * np.minimum(limit_rad, size)   # half of the shift's rotation angle
    out[:, lag:T - lag] = np.cos(half_shift) * q - np.sin(half_shift) * full / np.maximum(size, 1e-12)  # unit: full ⊥ q
    return out


class Evaluation:
    """Results for S segments: ``ok (S,)``, ``split (S,)`` frame to split at (infeasible ones),
    ``curves (S, 4, 4)`` uint8, worst ``rot_err (S,)`` radians and ``loc_err (S,)``."""

    def __init__(self, S: int):
        self.ok = np.ones(S, dtype=bool)
        self.split = np.zeros(S, dtype=np.int64)
        self.curves = np.broadcast_to(_LINEAR, (S, 4, 4)).copy()
        self.rot_err = np.zeros(S)
        self.loc_err = np.zeros(S)


def _worst_sample(values: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group of contiguous samples: (max value, index of its first occurrence)."""
    top = np.maximum.reduceat(values, starts)
    seg = np.repeat(np.arange(starts.shape[0]), np.diff(np.append(starts, values.shape[0])))
    pos = np.where(values >= top[seg], np.arange(values.shape[0]), values.shape[0])
    return top, np.minimum.reduceat(pos, starts)


def _monotone_fits(e: np.ndarray, band: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Per sample: whether a non-decreasing path from 0 to 1 can pass within the bands so far
    (samples contiguous per segment, in time order)."""
    lo = np.clip(e - band, -2.0, 3.0) + 8.0 * seg
    hi = np.clip(e + band, -2.0, 3.0) + 8.0 * seg
    return (np.maximum.accumulate(lo) <= hi) & (e - band <= 1.0) & (e + band >= 0.0)


def _staged_fit(prob, u, target, weight, n, group, group_error, near):
    """Fit ``n`` problems, cheapest first; ``group (n,)`` is the segment of each problem and
    ``group_error(E) -> (G,)`` each segment's worst error over its tolerance (<= 1: feasible).

    1. y controls alone (x at 1/3, 2/3);
    2. where that misses: all four by Levenberg-Marquardt from there, longer for problems whose
       weighted squared error is below ``near (n,)``;
    3. where that still misses: LM again from the curve through the samples placed by chord
       length (:func:`.keyfit.chord_start`; the fit has local minima), the better kept.

    Returns ``(controls (n, 4), E (M,))``.
    """
    controls, E = fit_y_only(prob, u, target, weight, n)
    err = group_error(E)[group]
    for stage in (2, 3):
        redo = np.flatnonzero(err > 1.0)
        if redo.shape[0] == 0:
            break
        renumber = np.full(n, -1)
        renumber[redo] = np.arange(redo.shape[0])
        mask = renumber[prob] >= 0
        p2, u2, t2, w2 = renumber[prob[mask]], u[mask], target[mask], weight[mask]
        start = controls[redo] if stage == 2 else chord_start(p2, u2, t2, redo.shape[0])
        c2, e2 = fit_ease(p2, u2, t2, w2, redo.shape[0], start=start, near=near[redo])
        sums = np.searchsorted(p2, np.arange(redo.shape[0]))
        better = (np.add.reduceat(w2 * (e2 - t2) ** 2, sums) <= np.add.reduceat(w2 * (E[mask] - t2) ** 2, sums))
        if stage == 2:
            better[:] = True          # LM from stage 1's curve is at least as good before rounding
        controls[redo[better]] = c2[better]
        E = E.copy()
        E[mask] = np.where(better[p2], e2, E[mask])
        err = group_error(E)[group]
    return controls, E


def evaluate(m: SegmentEvaluator, bone: np.ndarray, a: np.ndarray, c: np.ndarray) -> Evaluation:
    """Fit and check segments (bone, a, c) ``(S,)`` each (a < c)."""
    S = bone.shape[0]
    out = Evaluation(S)
    L = c - a
    inner = np.flatnonzero(L >= 2)
    if inner.shape[0] == 0:
        m.remember(bone, a, c, out)
        return out
    counts = L[inner] - 1
    seg = np.repeat(inner, counts)                                   # segment of each sample
    first = np.repeat(np.cumsum(counts) - counts, counts)
    frame = a[seg] + 1 + (np.arange(seg.shape[0]) - first)
    u = (frame - a[seg]) / L[seg]
    badness = np.zeros(seg.shape[0])
    for part in (_rotation_part, _location_part):
        part(m, bone, a, c, seg, frame, u, out, badness)
    _, where = _worst_sample(badness, np.cumsum(counts) - counts)
    split = frame[where]
    hinted = out.split[inner] > 0
    out.split[inner] = np.where(hinted, out.split[inner], split)
    m.remember(bone, a, c, out)
    return out


def _badness(cos_half_error: np.ndarray, cos_half_tol: float) -> np.ndarray:
    """About the angle error over the tolerance, from the cosines of their halves (sqrt(1 - cos)
    is nearly proportional to the angle; used only to rank frames)."""
    return np.sqrt(np.maximum(1.0 - cos_half_error, 0.0) / max(1.0 - cos_half_tol, 1e-300))


def _rotation_part(m, bone, a, c, seg, frame, u, out, badness) -> None:
    rb = m.rot_of[bone]
    has = rb >= 0
    if not np.any(has):
        return
    sel = np.flatnonzero(has[seg])                        # samples of rotating tracks
    segs = np.flatnonzero(has & (c - a >= 2))
    if segs.shape[0] == 0:
        return
    qa = m.key_rot[rb[segs], a[segs]]
    qc = m.key_rot[rb[segs], c[segs]]
    d = np.sum(qa * qc, axis=-1)
    qc = np.where(d[:, None] < 0.0, -qc, qc)
    d = np.clip(np.abs(d), 0.0, 1.0)
    theta = np.arccos(d)
    sin_t = np.sqrt(np.maximum(1.0 - d * d, 0.0))
    moving = sin_t > 1e-9
    w = np.where(moving[:, None], (qc - d[:, None] * qa) / np.where(moving, sin_t, 1.0)[:, None], 0.0)
    slot = np.full(seg.max() + 1 if seg.shape[0] else 1, -1)
    slot[segs] = np.arange(segs.shape[0])
    k = slot[seg[sel]]                                    # row in segs of each sample
    q = m.rot_flat[rb[seg[sel]] * m.T + frame[sel]]
    A = np.einsum("ij,ij->i", q, qa[k])
    B = np.einsum("ij,ij->i", q, w[k])
    r = np.hypot(A, B)
    alpha = np.arctan2(B, A)
    th = theta[k]
    alpha = np.where(alpha < 0.5 * th - 0.5 * np.pi, alpha + np.pi, alpha)
    alpha = np.where(alpha > 0.5 * th + 0.5 * np.pi, alpha - np.pi, alpha)
    uu = u[sel]
    cos_half = m.cos_half
    tol = 2.0 * np.arccos(cos_half)
    mk = moving[k]
    # the error of plain linear easing (cos of half the angle): where to split a segment that
    # cannot be fitted; the angle itself only per segment (arccos is monotone)
    lin_cos = np.where(mk, r * np.cos(th * uu - alpha), np.abs(A))
    sample_bad = _badness(lin_cos, cos_half)
    ok_sample = np.where(mk, r, np.abs(A)) >= cos_half
    safe_th = np.where(th > 0, th, 1.0)
    e = np.where(mk, alpha / safe_th, uu)
    band = np.where(ok_sample & mk, np.arccos(np.clip(cos_half / np.maximum(r, 1e-300), -1.0, 1.0)) / safe_th, 0.0)
    ok_sample &= np.where(mk, _monotone_fits(e, band, k), True)
    starts = np.searchsorted(k, np.arange(segs.shape[0]))
    pre_ok = np.logical_and.reduceat(ok_sample, starts)
    seg_err = 2.0 * np.arccos(np.clip(np.minimum.reduceat(lin_cos, starts), -1.0, 1.0))  # holds, failures
    fit = np.flatnonzero(pre_ok & moving)
    curves_r = np.broadcast_to(_LINEAR, (segs.shape[0], 4)).copy()
    if fit.shape[0]:
        fslot = np.full(segs.shape[0], -1)
        fslot[fit] = np.arange(fit.shape[0])
        fs = np.flatnonzero(fslot[k] >= 0)                # samples of fitted segments
        prob = fslot[k[fs]]
        fstarts = np.searchsorted(prob, np.arange(fit.shape[0]))
        r_f, th_f, al_f = r[fs], th[fs], alpha[fs]

        def worst(E):             # each fitted segment's worst angle error (radians)
            return 2.0 * np.arccos(np.clip(np.minimum.reduceat(r_f * np.cos(th_f * E - al_f), fstarts), -1.0, 1.0))

        weight = 1.0 / np.maximum(band[fs], 1e-6) ** 2
        # near the tolerance: a sum of squared band-relative errors of a few per sample
        near = NEAR_MISS ** 2 * np.diff(np.append(fstarts, fs.shape[0]))
        controls, E = _staged_fit(prob, uu[fs], e[fs], weight, fit.shape[0], np.arange(fit.shape[0]),
                                  lambda E: worst(E) / tol, near)
        seg_err[fit] = worst(E)
        sample_bad[fs] = _badness(r_f * np.cos(th_f * E - al_f), cos_half)
        curves_r[fit] = np.round(controls * 127.0).astype(np.uint8)
    ok = np.where(moving, pre_ok & (seg_err <= tol * (1.0 + 1e-9)), pre_ok)
    if m.blender_rad is not None and np.any(ok & moving & (theta > m.blender_safe_theta)):
        chk = np.flatnonzero(ok & moving & (theta > m.blender_safe_theta))
        _, worst = nlerp_y_controls(c[segs[chk]] - a[segs[chk]], theta[chk], curves_r[chk].astype(float) / 127.0)
        failed = chk[worst > m.blender_rad]
        ok[failed] = False
        out.split[segs[failed]] = (a[segs[failed]] + c[segs[failed]]) // 2    # a turn too long for Blender: halve it
    badness[sel] = np.maximum(badness[sel], sample_bad)
    out.ok[segs] &= ok
    out.rot_err[segs] = seg_err
    out.curves[segs, 3] = curves_r


def _location_part(m, bone, a, c, seg, frame, u, out, badness) -> None:
    lb = m.loc_of[bone]
    has = lb >= 0
    segs = np.flatnonzero(has & (c - a >= 2))
    if segs.shape[0] == 0:
        return
    sel = np.flatnonzero(has[seg])
    slot = np.full(seg.max() + 1, -1)
    slot[segs] = np.arange(segs.shape[0])
    k = slot[seg[sel]]
    pa = m.loc[lb[segs], a[segs]]                          # (Sl, 3)
    delta = m.loc[lb[segs], c[segs]] - pa
    p = m.loc[lb[seg[sel]], frame[sel]]                    # (Ml, 3)
    uu = u[sel]
    tol = m.tol.position
    lin = np.linalg.norm(pa[k] + delta[k] * uu[:, None] - p, axis=-1)
    sample_bad = lin / tol
    moving = np.abs(delta) > 1e-9                          # (Sl, 3)
    mv = moving[k]
    e = np.where(mv, (p - pa[k]) / np.where(moving, delta, 1.0)[k], uu[:, None])
    band = np.where(mv, tol / np.where(moving, np.abs(delta), 1.0)[k], np.inf)
    ok_sample = np.all(np.where(mv, True, np.abs(p - pa[k]) <= tol), axis=-1)
    for ch in range(3):
        ok_sample &= np.where(mv[:, ch], _monotone_fits(e[:, ch], np.minimum(band[:, ch], 4.0), k), True)
    starts = np.searchsorted(k, np.arange(segs.shape[0]))
    pre_ok = np.logical_and.reduceat(ok_sample, starts)
    seg_err = np.maximum.reduceat(lin, starts)
    curves = np.broadcast_to(_LINEAR, (segs.shape[0], 3, 4)).copy()
    fit = np.flatnonzero(pre_ok & np.any(moving, axis=-1))
    if fit.shape[0]:
        fslot = np.full(segs.shape[0], -1)
        fslot[fit] = np.arange(fit.shape[0])
        fs = np.flatnonzero(fslot[k] >= 0)                 # samples of fitted segments
        row = fslot[k[fs]]
        # one fit problem per (fitted segment, moving channel), numbered row-major
        pid = np.full((fit.shape[0], 3), -1)
        mov = moving[fit]
        pid[mov] = np.arange(int(mov.sum()))
        samp, chan = np.nonzero(mov[row])                 # (sample of fs, channel) pairs
        prob = pid[row[samp], chan]
        order = np.lexsort((samp, prob))
        samp, chan, prob = samp[order], chan[order], prob[order]
        d = delta[k[fs[samp]], chan]
        pa_f, delta_f, p_f = pa[k[fs]], delta[k[fs]], p[fs]
        fstarts = np.searchsorted(row, np.arange(fit.shape[0]))
        problem_segment = np.nonzero(mov)[0]              # fitted segment of each problem (row-major)

        def errors(E):
            eased = np.repeat(uu[fs][:, None], 3, axis=1)
            eased[samp, chan] = E
            return np.linalg.norm(pa_f + delta_f * eased - p_f, axis=-1)

        n_prob = int(mov.sum())
        near = (NEAR_MISS * tol) ** 2 * np.bincount(prob, minlength=n_prob)
        controls, E = _staged_fit(prob, uu[fs[samp]], e[fs[samp], chan], d * d, n_prob,
                                  problem_segment, lambda E: np.maximum.reduceat(errors(E), fstarts) / tol, near)
        fit_rows, fit_chans = np.nonzero(mov)
        curves[fit[fit_rows], fit_chans] = np.round(controls[pid[fit_rows, fit_chans]] * 127.0).astype(np.uint8)
        err = errors(E)
        seg_err[fit] = np.maximum.reduceat(err, fstarts)
        sample_bad[fs] = err / tol
    ok = pre_ok & (seg_err <= tol * (1.0 + 1e-9))
    badness[sel] = np.maximum(badness[sel], sample_bad)
    out.ok[segs] &= ok
    out.loc_err[segs] = seg_err
    out.curves[segs, :3] = curves


