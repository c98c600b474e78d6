# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation metrics on joint positions (the skeleton's forward kinematics).

Every metric takes joints ``(T, J, 3)`` in MMD units (left-handed, +Y up, the
floor at y = 0) sampled at ``fps`` frames per second, frame i at time
``start_time + i / fps``.  Callers pass the body joints they want measured
(the evaluation uses the 22 FK bones of ``skeleton.STANDARD``, not the IK
targets, which a generated pose leaves at rest).  Times are in seconds.

Definitions (the parameters are module constants, stated in the report):

Beat alignment, two published forms.  Motion beats are local minima of the
joint speed.  A speed sample i is the joint displacement from frame i to
i + 1 times fps, so it sits at time ``(i + 0.5) / fps``.

* FACT (Li et al. 2021, AIST++; ``mint/tools/calculate_beat_scores.py``):
  speed = sum over joints of |Δx|, no smoothing; a motion beat is a sample
  strictly lower than every other sample within ±``FACT_ORDER_S`` (10 frames
  at their 60 fps); the score averages, **over motion beats**,
  exp(-d² / 2σ²) with d the distance to the nearest music beat.
* Bailando (Siyao et al. 2022; ``utils/beat_align_score.py``): speed = mean
  over joints of |Δx|, smoothed by a Gaussian of ``BAILANDO_SMOOTH_S``
  (5 frames at 60 fps); a motion beat is any strict local minimum; the score
  averages, **over music beats**, exp(-d² / 2σ²) to the nearest motion beat.

Both papers use σ = 3 frames at 60 fps; we keep it in seconds,
``BEAT_SIGMA_S`` = 0.05 s, so the score means the same at any frame rate
(motion beats are quantised to the frame rate: at 30 fps a minimum is at most
1/60 s off, which costs at most 5.4 % of a perfect score).  Only music beats
inside the motion's time span count.

Foot skating.  The four sole points (ankles and toes) are in contact while
they are low (each within ``CONTACT_HEIGHT`` of its rest height above the
floor, at both ends of a frame step) and slow (3-D speed at most
``CONTACT_SPEED`` over that step).  Skating is the horizontal (x, z) distance
they travel while in contact, averaged over the four points, per second of
dance (MMD units / s); a planted foot scores 0.

Joins.  Jerk is the third difference of the joint positions times fps³
(units / s³), averaged over joints (|·| per joint).  A jerk sample spans
frames i..i+3; it is *inside* a window when those four frames lie strictly
within the half bar that a single window covers (bar positions (n, n + 0.5)),
and *at a join* otherwise (the cross-fade over beats 3–4 and its edges).

Novelty and diversity compare windows of joints ``(N, S, J, 3)`` sampled on one
grid, after removing each window's mean horizontal position of the root joint
(a move danced elsewhere on the stage is the same move).  The distance of two
windows is the mean over samples and joints of the Euclidean distance (MMD
units).  Novelty of a window is the distance to its nearest training window
(0 = a copy); diversity is the mean pairwise distance.

Distribution distance: the Fréchet distance between Gaussians fitted to
per-window feature vectors (FID_k on :func:`kinetic_features`, FID_g on
:func:`geometric_features`), after standardising every feature by the
reference (real) windows' mean and standard deviation.  The matrix square root
is taken by symmetric eigendecompositions; nothing is inverted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# how different two moves look is the model stage's (training sets copies aside with it); re-exported here
from ..model.move_distance import (COPY_DISTANCE, body_joint_indices, center_windows, pose_body_joints,  # noqa: F401
                                   window_distances)

__all__ = [
    "BEAT_SIGMA_S", "COPY_DISTANCE", "FACT_ORDER_S", "BAILANDO_SMOOTH_S", "CONTACT_HEIGHT", "CONTACT_SPEED",
    "KINETIC_JOINTS", "GEOMETRIC_FEATURES", "SOLE_JOINTS",
    "body_joint_indices", "pose_body_joints", "joint_speed", "speed_times",
    "motion_beats_fact", "motion_beats_bailando", "alignment_over", "beat_alignment_fact",
    "beat_alignment_bailando", "BeatAlignment", "beat_alignment",
    "FootSkating", "foot_skating",
    "jerk", "JoinJerk", "join_jerk",
    "center_windows", "window_distances", "novelty", "diversity", "sequence_diversity",
    "kinetic_features", "geometric_features", "frechet_distance", "feature_frechet_distance",
]

#: σ of the beat alignment kernel (s): 3 frames at 60 fps, as FACT and Bailando use.
BEAT_SIGMA_S = 3.0 / 60.0
#: FACT's minimum half-width around a motion beat (s): argrelextrema order 10 at 60 fps.
FACT_ORDER_S = 10.0 / 60.0
#: Bailando's Gaussian smoothing of the speed (s): gaussian_filter σ = 5 frames at 60 fps.
BAILANDO_SMOOTH_S = 5.0 / 60.0
#: A sole point is low while within this height of its rest height (MMD units, 0.5 ≈ 4 cm).
CONTACT_HEIGHT = 0.5
#: ... and slow while its 3-D speed is at most this (MMD units / s, 12.5 ≈ 1 m/s).
CONTACT_SPEED = 12.5
#: The sole points: (bone name, rest height above the floor in MMD units).
SOLE_JOINTS = (("左足首", 1.34), ("右足首", 1.34), ("左つま先", 0.0), ("右つま先", 0.0))
#: Joints of the kinetic features.
KINETIC_JOINTS = ("センター", "頭", "左手首", "右手首", "左足首", "右足首")
#: Names of the geometric features, in order (all window means, MMD units or radians).
GEOMETRIC_FEATURES = (
    "wrist-wrist distance", "left wrist-head distance", "right wrist-head distance",
    "ankle-ankle distance", "left wrist height over centre", "right wrist height over centre",
    "left ankle height", "right ankle height", "centre height", "trunk lean (rad)",
    "left wrist reach from neck (horizontal)", "right wrist reach from neck (horizontal)",
)


def _check_joints(joints) -> np.ndarray:
    joints = np.asarray(joints, dtype=float)
    if joints.ndim != 3 or joints.shape[2] != 3:
        raise ValueError(f"joints must be (T, J, 3), got {joints.shape}")
    return joints


# ---------------------------------------------------------------------------
# Beat alignment
# ---------------------------------------------------------------------------

def joint_speed(joints, fps: float, *, reduce: str = "mean") -> np.ndarray:
    """Joint speed between consecutive frames (units / s), reduced over joints.

    Args:
        joints: (T, J, 3).
        fps: frames per second.
        reduce: "mean" or "sum" over joints.

    Returns:
        (T - 1,) speed; sample i spans frames i, i + 1 (time (i + 0.5) / fps).
    """
    joints = _check_joints(joints)
    step = np.linalg.norm(np.diff(joints, axis=0), axis=2) * fps  # (T-1, J)
    if reduce == "mean":
        return step.mean(axis=1)
    if reduce == "sum":
        return step.sum(axis=1)
    raise ValueError(f"reduce must be 'mean' or 'sum', got {reduce!r}")


def speed_times(num_frames: int, fps: float, start_time: float = 0.0) -> np.ndarray:
    """(T - 1,) times of the speed samples of a T-frame motion."""
    return start_time + (np.arange(max(num_frames - 1, 0)) + 0.5) / fps


def motion_beats_fact(joints, fps: float, *, start_time: float = 0.0,
                      order_s: float = FACT_ORDER_S) -> np.ndarray:
    """FACT's motion beats: (K,) times of samples of the summed joint speed lower than all within ±order."""
    from scipy.signal import argrelextrema

    speed = joint_speed(joints, fps, reduce="sum")
    if speed.size < 3:
        return np.zeros(0)
    order = max(1, int(round(order_s * fps)))
    idx = argrelextrema(speed, np.less, order=order)[0]
    return speed_times(speed.size + 1, fps, start_time)[idx]


def motion_beats_bailando(joints, fps: float, *, start_time: float = 0.0,
                          smooth_s: float = BAILANDO_SMOOTH_S) -> np.ndarray:
    """Bailando's motion beats: (K,) times of strict local minima of the Gaussian-smoothed mean joint speed."""
    from scipy.ndimage import gaussian_filter1d
    from scipy.signal import argrelextrema

    speed = joint_speed(joints, fps, reduce="mean")
    if speed.size < 3:
        return np.zeros(0)
    if smooth_s > 0:
        speed = gaussian_filter1d(speed, smooth_s * fps, mode="reflect")
    idx = argrelextrema(speed, np.less)[0]
    return speed_times(speed.size + 1, fps, start_time)[idx]


def alignment_over(from_times, to_times, sigma_s: float = BEAT_SIGMA_S) -> float:
    """Mean over ``from_times (K,)`` of exp(-d² / 2σ²), d the distance to the nearest of ``to_times (L,)``.

    0.0 when either set is empty.
    """
    a = np.asarray(from_times, dtype=float).ravel()
    b = np.sort(np.asarray(to_times, dtype=float).ravel())
    if a.size == 0 or b.size == 0:
        return 0.0
    if b.size == 1:
        d = np.abs(a - b[0])
    else:
        k = np.clip(np.searchsorted(b, a), 1, b.size - 1)
        d = np.minimum(np.abs(a - b[k - 1]), np.abs(a - b[k]))
    return float(np.mean(np.exp(-d ** 2 / (2.0 * sigma_s ** 2))))


def _beats_in_span(music_beats, t0: float, t1: float) -> np.ndarray:
    mb = np.asarray(music_beats, dtype=float).ravel()
    return mb[(mb >= t0) & (mb <= t1)]


def beat_alignment_fact(joints, fps: float, music_beats, *, start_time: float = 0.0,
                        sigma_s: float = BEAT_SIGMA_S) -> float:
    """FACT's beat alignment score of a motion against music beat times (s): over motion beats."""
    joints = _check_joints(joints)
    mb = _beats_in_span(music_beats, start_time, start_time + (joints.shape[0] - 1) / fps)
    return alignment_over(motion_beats_fact(joints, fps, start_time=start_time), mb, sigma_s)


def beat_alignment_bailando(joints, fps: float, music_beats, *, start_time: float = 0.0,
                            sigma_s: float = BEAT_SIGMA_S) -> float:
    """Bailando's beat alignment score of a motion against music beat times (s): over music beats."""
    joints = _check_joints(joints)
    mb = _beats_in_span(music_beats, start_time, start_time + (joints.shape[0] - 1) / fps)
    return alignment_over(mb, motion_beats_bailando(joints, fps, start_time=start_time), sigma_s)


@dataclass(frozen=True)
class BeatAlignment:
    """Both beat alignment scores (0..1) and the motion beats they used (times in s)."""

    fact: float
    bailando: float
    motion_beats_fact: np.ndarray
    motion_beats_bailando: np.ndarray
    num_music_beats: int


def beat_alignment(joints, fps: float, music_beats, *, start_time: float = 0.0,
                   sigma_s: float = BEAT_SIGMA_S) -> BeatAlignment:
    """Both published beat alignment scores of ``joints (T, J, 3)`` against ``music_beats (B,)`` seconds."""
    joints = _check_joints(joints)
    mb = _beats_in_span(music_beats, start_time, start_time + (joints.shape[0] - 1) / fps)
    fact_beats = motion_beats_fact(joints, fps, start_time=start_time)
    bail_beats = motion_beats_bailando(joints, fps, start_time=start_time)
    return BeatAlignment(fact=alignment_over(fact_beats, mb, sigma_s),
                         bailando=alignment_over(mb, bail_beats, sigma_s),
                         motion_beats_fact=fact_beats, motion_beats_bailando=bail_beats,
                         num_music_beats=int(mb.size))


# ---------------------------------------------------------------------------
# Foot skating
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class FootSkating:
    """Horizontal sliding of the sole points while in contact.

    Attributes:
        per_second: mean over the sole points of the horizontal distance slid
            in contact, per second of dance (MMD units / s).
        contact_fraction: fraction of (point, frame step) pairs in contact.
    """

    per_second: float
    contact_fraction: float


def foot_skating(joints, fps: float, sole_indices, rest_heights, *,
                 contact_height: float = CONTACT_HEIGHT,
                 contact_speed: float = CONTACT_SPEED) -> FootSkating:
    """Foot skating of a motion.

    Args:
        joints: (T, J, 3), T ≥ 2.
        fps: frames per second.
        sole_indices: (P,) joint indices of the sole points.
        rest_heights: (P,) their rest heights above the floor (MMD units).

    Returns:
        :class:`FootSkating`.
    """
    joints = _check_joints(joints)
    if joints.shape[0] < 2:
        raise ValueError("foot skating needs at least two frames")
    pts = joints[:, np.asarray(sole_indices, dtype=int)]  # (T, P, 3)
    rest = np.asarray(rest_heights, dtype=float)[None, :]
    low = pts[:, :, 1] - rest <= contact_height  # (T, P)
    step = np.diff(pts, axis=0)  # (T-1, P, 3)
    speed3 = np.linalg.norm(step, axis=2) * fps
    horizontal = np.linalg.norm(step[:, :, [0, 2]], axis=2)  # units per step
    contact = low[:-1] & low[1:] & (speed3 <= contact_speed)
    duration = (joints.shape[0] - 1) / fps
    slid = np.where(contact, horizontal, 0.0).sum(axis=0)  # (P,)
    return FootSkating(per_second=float(slid.mean() / duration), contact_fraction=float(contact.mean()))


# ---------------------------------------------------------------------------
# Jerk at window joins
# ---------------------------------------------------------------------------

def jerk(joints, fps: float) -> np.ndarray:
    """(T - 3,) mean over joints of |third difference| · fps³ (units / s³); sample i spans frames i..i+3."""
    joints = _check_joints(joints)
    if joints.shape[0] < 4:
        return np.zeros(0)
    d3 = np.diff(joints, n=3, axis=0) * fps ** 3
    return np.linalg.norm(d3, axis=2).mean(axis=1)


@dataclass(frozen=True)
class JoinJerk:
    """Mean jerk (units / s³) at window joins and inside windows, and their ratio (joins / inside)."""

    at_joins: float
    inside: float
    ratio: float


def join_jerk(joints, fps: float, frame_positions) -> JoinJerk:
    """Jerk at window joins versus inside windows.

    Args:
        joints: (T, J, 3).
        fps: frames per second.
        frame_positions: (T,) bar positions of the frames (beat grid positions;
            bar starts are integers, window n alone covers (n, n + 0.5)).
    """
    joints = _check_joints(joints)
    p = np.asarray(frame_positions, dtype=float)
    if p.shape != (joints.shape[0],):
        raise ValueError(f"frame_positions must be ({joints.shape[0]},), got {p.shape}")
    j = jerk(joints, fps)
    if j.size == 0:
        return JoinJerk(float("nan"), float("nan"), float("nan"))
    first, last = p[:-3], p[3:]
    bar = np.floor(first)
    inside = (np.floor(last) == bar) & (first - bar > 0.0) & (last - bar < 0.5)
    at = float(j[~inside].mean()) if np.any(~inside) else float("nan")
    ins = float(j[inside].mean()) if np.any(inside) else float("nan")
    ratio = at / ins if np.isfinite(at) and np.isfinite(ins) and ins > 0 else float("nan")
    return JoinJerk(at_joins=at, inside=ins, ratio=ratio)


# ---------------------------------------------------------------------------
# Novelty and diversity
# ---------------------------------------------------------------------------

def novelty(generated, training, *, root_index: int = 0) -> np.ndarray:
    """(N,) distance of each generated window ``(N,S,J,3)`` to its nearest training window ``(M,S,J,3)``."""
    d = window_distances(generated, training, root_index=root_index)
    return d.min(axis=1)


def diversity(windows, *, root_index: int = 0) -> float:
    """Mean pairwise distance between the windows ``(N, S, J, 3)`` (N ≥ 2) of one dance."""
    w = center_windows(windows, root_index)
    n = w.shape[0]
    if n < 2:
        return float("nan")
    d = window_distances(w, w, centred=True)
    return float(d[np.triu_indices(n, k=1)].mean())


def sequence_diversity(sequences) -> float:
    """Mean pairwise per-frame, per-joint distance between dances ``(T, J, 3)`` of one song (e.g. seeds)."""
    seqs = [_check_joints(s) for s in sequences]
    if len(seqs) < 2:
        return float("nan")
    T = min(s.shape[0] for s in seqs)
    vals = [np.linalg.norm(seqs[i][:T] - seqs[k][:T], axis=2).mean()
            for i in range(len(seqs)) for k in range(i + 1, len(seqs))]
    return float(np.mean(vals))


# ---------------------------------------------------------------------------
# Distribution distance (FID_k / FID_g style)
# ---------------------------------------------------------------------------

def kinetic_features(segment, fps: float, joint_indices) -> np.ndarray:
    """Kinetic features of one window of motion.

    For each of the joints (``KINETIC_JOINTS`` in the evaluation): RMS horizontal
    speed, RMS vertical speed (units / s) and mean acceleration magnitude
    (units / s²) over the segment.

    Args:
        segment: (L, J, 3) joints, L ≥ 3.
        fps: frames per second.
        joint_indices: (K,) joints to describe.

    Returns:
        (3K,) features, joint by joint.
    """
    seg = _check_joints(segment)[:, np.asarray(joint_indices, dtype=int)]
    if seg.shape[0] < 3:
        raise ValueError("kinetic features need at least three frames")
    vel = np.diff(seg, axis=0) * fps  # (L-1, K, 3)
    acc = np.diff(seg, n=2, axis=0) * fps ** 2
    h = np.sqrt(np.mean(vel[..., 0] ** 2 + vel[..., 2] ** 2, axis=0))
    v = np.sqrt(np.mean(vel[..., 1] ** 2, axis=0))
    a = np.linalg.norm(acc, axis=2).mean(axis=0)
    return np.stack([h, v, a], axis=1).ravel()


def geometric_features(segment, names) -> np.ndarray:
    """Geometric features of one window of motion (``GEOMETRIC_FEATURES``, window means).

    Args:
        segment: (L, J, 3) joints of the standard skeleton.
        names: the J bone names (``STANDARD.names``), to find the joints.

    Returns:
        (12,) features.
    """
    seg = _check_joints(segment)
    ix = {n: i for i, n in enumerate(names)}

    def j(name):
        return seg[:, ix[name]]

    def dist(a, b):
        return np.linalg.norm(a - b, axis=1)

    lw, rw, head, neck = j("左手首"), j("右手首"), j("頭"), j("首")
    la, ra, centre = j("左足首"), j("右足首"), j("センター")
    trunk = neck - centre
    lean = np.arctan2(np.linalg.norm(trunk[:, [0, 2]], axis=1), trunk[:, 1])
    feats = [
        dist(lw, rw), dist(lw, head), dist(rw, head), dist(la, ra),
        lw[:, 1] - centre[:, 1], rw[:, 1] - centre[:, 1],
        la[:, 1], ra[:, 1], centre[:, 1], lean,
        np.linalg.norm((lw - neck)[:, [0, 2]], axis=1), np.linalg.norm((rw - neck)[:, [0, 2]], axis=1),
    ]
    return np.array([f.mean() for f in feats])


def _sqrt_psd(c: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh((c + c.T) / 2.0)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def frechet_distance(mu1, cov1, mu2, cov2) -> float:
    """Fréchet distance² between N(mu1, cov1) and N(mu2, cov2).

    |μ1 - μ2|² + tr(Σ1) + tr(Σ2) - 2 tr((Σ1^½ Σ2 Σ1^½)^½), which equals the usual
    tr((Σ1 Σ2)^½) form; square roots by symmetric eigendecomposition.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, float)), np.atleast_1d(np.asarray(mu2, float))
    cov1, cov2 = np.atleast_2d(np.asarray(cov1, float)), np.atleast_2d(np.asarray(cov2, float))
    s1 = _sqrt_psd(cov1)
    inner = s1 @ cov2 @ s1
    ev = np.linalg.eigvalsh((inner + inner.T) / 2.0)
    tr_sqrt = np.sum(np.sqrt(np.clip(ev, 0.0, None)))
    d = float(np.sum((mu1 - mu2) ** 2) + np.trace(cov1) + np.trace(cov2) - 2.0 * tr_sqrt)
    return max(d, 0.0)


def feature_frechet_distance(features, reference) -> float:
    """Fréchet distance between Gaussians fitted to ``features (N, F)`` and ``reference (M, F)``.

    Every feature is first standardised by the reference's mean and standard
    deviation (floored at 1 % of the feature's mean magnitude, so a nearly
    constant reference feature does not dominate).  N, M ≥ 2.
    """
    x = np.asarray(features, dtype=float)
    r = np.asarray(reference, dtype=float)
    if x.ndim != 2 or r.ndim != 2 or x.shape[1] != r.shape[1]:
        raise ValueError(f"features must be (N, F) and (M, F), got {x.shape}, {r.shape}")
    if x.shape[0] < 2 or r.shape[0] < 2:
        raise ValueError("the Fréchet distance needs at least two windows on each side")
    mean, std = r.mean(axis=0), r.std(axis=0)
    # a (nearly) constant reference feature is scaled by 1 % of its size instead of blowing up
    std = np.maximum(std, np.maximum(0.01 * np.abs(mean), 1e-9))
    x = (x - mean) / std
    r = (r - mean) / std
    return frechet_distance(x.mean(axis=0), np.cov(x, rowvar=False), r.mean(axis=0), np.cov(r, rowvar=False))
