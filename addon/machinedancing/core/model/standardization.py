# SPDX-License-Identifier: GPL-3.0-or-later
"""Standardisation of poses and music windows, and the quaternion reference hemispheres.

Quaternion signs are made consistent first: per bone a reference quaternion r (the
principal eigenvector of Σ q qᵀ over all training samples, w ≥ 0); each window's track of
that bone is made sign-continuous along the window and then flipped as a whole if
Σ_s q_s·r < 0.  So signs agree across windows and dances, and a window with a turn through
180° stays continuous.  Then each of the 79 (and 32) dimensions is shifted by its mean and
divided by its standard deviation over all training samples (floored, so a bone that hardly
moves is not blown up to unit variance).  The GPs (zero mean, unit amplitude) work on these
numbers; generation de-standardises and renormalises the quaternions.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..motion import quat
from ..motion.skeleton import POSE_DIM, POSE_ROTATION_BONES, pose_rotation_slice


#: Floors of the per-dimension standard deviation: centre position (MMD units,
#: 0.1 ≈ 8 mm), quaternion components (0.01 ≈ 1.1° of rotation), music features
#: (MFCC units).  Below these a dimension's spread is jitter, not motion.
STD_FLOOR_POSITION = 0.1


STD_FLOOR_QUATERNION = 0.01


STD_FLOOR_MUSIC = 1e-3


#: Music standardisation blocks: MFCC 1..16 and ΔMFCC 1..16 each share one spread.
MUSIC_BLOCKS = (slice(0, 16), slice(16, 32))


#: How music feature windows are standardised before the music GPs see them:
#: "song-mean" (the default) — minus the song's own per-dimension means (cepstral
#: mean normalisation: a louder or differently mastered copy of a song gets the
#: same dance), divided by the training set's per-block spreads; "song" — the
#: song's own means and spreads; "global" — the training set's means and spreads
#: (the paper's literal choice).  On the bundled data "song-mean" and "global"
#: score the same held out; "global" changes the dance when the same song is
#: played 10 dB quieter, and "song" freezes on one vocabulary for songs unlike
#: the training song (figures in the report of the model work).
MUSIC_NORMALISATIONS = ("song-mean", "song", "global")


@dataclass(frozen=True)
class Standardizer:
    """Per-dimension affine map to zero mean, unit spread: ``z = (x - mean) / std``.

    Attributes: ``mean (d,)``, ``std (d,)`` (> 0).
    """

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, samples: np.ndarray, floor: np.ndarray | float) -> "Standardizer":
        """From samples ``(..., d)`` (all leading axes pooled); std floored at ``floor`` ((d,) or scalar)."""
        x = np.asarray(samples, dtype=float).reshape(-1, np.shape(samples)[-1])
        return cls(x.mean(axis=0), np.maximum(x.std(axis=0), floor))

    @classmethod
    def fit_blocks(cls, samples: np.ndarray, blocks: Sequence[slice], floor: float) -> "Standardizer":
        """Per-dimension means, one spread per block of dimensions (the RMS of its dimensions' stds).

        Keeps the relative sizes of the dimensions inside a block (for MFCCs: the
        low coefficients, which carry timbre, are not drowned by the near-constant
        high ones).
        """
        x = np.asarray(samples, dtype=float).reshape(-1, np.shape(samples)[-1])
        std = x.std(axis=0)
        out = np.empty_like(std)
        for b in blocks:
            out[b] = max(float(np.sqrt(np.mean(std[b] ** 2))), floor)
        return cls(x.mean(axis=0), out)

    def transform(self, x: np.ndarray) -> np.ndarray:
        """``(..., d)`` -> standardised ``(..., d)``."""
        return (np.asarray(x, dtype=float) - self.mean) / self.std

    def inverse(self, z: np.ndarray) -> np.ndarray:
        """Standardised ``(..., d)`` -> original units ``(..., d)``."""
        return np.asarray(z, dtype=float) * self.std + self.mean


def pose_std_floor() -> np.ndarray:
    """(79,) the standard-deviation floors of the pose dimensions."""
    floor = np.full(POSE_DIM, STD_FLOOR_QUATERNION)
    floor[:3] = STD_FLOOR_POSITION
    return floor


def normalise_music(music_windows: np.ndarray, training: Standardizer, mode: str,
                    inside: np.ndarray | None = None) -> np.ndarray:
    """Standardised music windows (N, S, 32) of one song (see :data:`MUSIC_NORMALISATIONS`).

    Args:
        music_windows: (N, S, 32) raw feature windows of one song.
        training: the pooled training standardisation (per-dimension mean, per-block std).
        mode: "song", "song-mean" or "global".
        inside: (N, S) bool, the samples inside the song (the song's statistics use
            only those); None = all.
    """
    x = np.asarray(music_windows, dtype=float)
    if mode == "global" or x.shape[0] == 0:
        return training.transform(x)
    samples = x[inside] if inside is not None and np.any(inside) else x.reshape(-1, x.shape[-1])
    own = Standardizer.fit_blocks(samples, MUSIC_BLOCKS, STD_FLOOR_MUSIC)
    if mode == "song-mean":
        own = Standardizer(own.mean, training.std)
    return own.transform(x)


def quaternion_reference(pose_samples: np.ndarray) -> np.ndarray:
    """Per bone, the sign-free mean rotation of training samples: (19, 4), w ≥ 0.

    Args:
        pose_samples: (..., 79) poses (leading axes pooled).

    The principal eigenvector of Σ q qᵀ (invariant to each sample's sign).
    """
    x = np.asarray(pose_samples, dtype=float).reshape(-1, POSE_DIM)
    ref = np.empty((len(POSE_ROTATION_BONES), 4))
    for k in range(len(POSE_ROTATION_BONES)):
        q = quat.normalize(x[:, pose_rotation_slice(k)])
        w, u = np.linalg.eigh(q.T @ q)
        r = u[:, -1]
        pivot = 3 if abs(r[3]) > 1e-6 else int(np.argmax(np.abs(r)))
        ref[k] = r if r[pivot] >= 0 else -r
    return ref


def align_pose_windows(pose_windows: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Consistent quaternion signs: continuous along each window, its hemisphere that of ``reference``.

    Args:
        pose_windows: (N, S, 79) windows of poses (or (S, 79) for one window).
        reference: (19, 4) per-bone reference quaternions.

    Returns:
        The same shape, unit quaternions.
    """
    w = np.array(pose_windows, dtype=float)
    single = w.ndim == 2
    if single:
        w = w[None]
    for k in range(len(POSE_ROTATION_BONES)):
        cols = pose_rotation_slice(k)
        q = quat.make_continuous(quat.normalize(w[:, :, cols]), axis=1)     # (N, S, 4)
        side = np.sum(q @ reference[k], axis=1)                            # (N,)
        w[:, :, cols] = np.where(side[:, None, None] < 0, -q, q)
    return w[0] if single else w
