# SPDX-License-Identifier: GPL-3.0-or-later
"""The feet and the floor: the sole points, the centre height that keeps the lowest sole on the
floor, and when each sole point stands (contact), from the motion's own height and speed.

The sole points are the ankles (足首) and toes (つま先) of the standard skeleton; each has its
own floor level, its rest height (the ankle 1.34 u, the toe 0: a foot standing flat at rest).
A point's *height* is its world y minus that level: 0 on the floor, negative below it.

Floor.  :func:`floor_offsets` is the vertical shift of the whole body (the centre's height)
that puts the lowest sole point on the floor at every frame: minus a soft minimum of the four
heights (``-τ log Σ exp(-h / τ)``, τ = :data:`FLOOR_SOFTNESS`), which follows the plain minimum
within τ·log 4 (under 0.07 u) and turns smoothly where the lowest point changes (the plain minimum
would kink the centre's path there).  The hand-made dances keep their lowest sole within
-0.08 to 0.21 u of the floor 90 % of the time (median 0.00); a generated dance, averaging many
dancers, sinks to -0.4 u and floats to +0.6 u.

Contact.  :func:`detect_contacts`: a sole point stands while it is low (height at most
:data:`CONTACT_HEIGHT`) and slow (3-d speed at most :data:`CONTACT_SPEED`), runs shorter than
:data:`MIN_CONTACT_FRAMES` dropped and gaps up to :data:`MAX_GAP_FRAMES` closed (at 30 fps).
Why this way and not from the vocabularies' training windows: ``training/contact_probe.py``.

Arrays: T frames; soles ``(T, 4, 3)`` in :data:`SOLE_POINTS` order, MMD units.
"""
from __future__ import annotations

import numpy as np

from ..runs import true_runs
from .skeleton import STANDARD

__all__ = ["SOLE_POINTS", "SOLE_FLOOR_LEVELS", "FLOOR_SOFTNESS", "CONTACT_HEIGHT", "CONTACT_SPEED",
           "MIN_CONTACT_FRAMES", "MAX_GAP_FRAMES", "sole_indices", "sole_points", "sole_heights",
           "floor_offsets", "point_speeds", "detect_contacts", "clean_runs"]

#: The sole points: left ankle, left toe, right ankle, right toe (each foot's ankle, then its toe).
SOLE_POINTS = ("左足首", "左つま先", "右足首", "右つま先")
#: Each sole point's floor level: its rest height (MMD units).
SOLE_FLOOR_LEVELS = np.array([STANDARD.rest_heads[STANDARD.index(n), 1] for n in SOLE_POINTS])
#: τ of the soft minimum of the sole heights the centre keeps on the floor (MMD units).
FLOOR_SOFTNESS = 0.05
#: A sole point is low while at most this far above its floor level (MMD units, 0.3 ≈ 2.4 cm) ...
CONTACT_HEIGHT = 0.3
#: ... and slow while its 3-d speed is at most this (MMD units / s; the report's own contact speed, fitted
#: leaving one song out with the hold's limit and the centre's smoothing, ``training/planting_fit.py``).
CONTACT_SPEED = 12.5
#: Contacts shorter than this many frames (at 30 fps) are not contacts ...
MIN_CONTACT_FRAMES = 3
#: ... and gaps up to this many frames inside one are closed.
MAX_GAP_FRAMES = 2


def sole_indices(skeleton=STANDARD) -> np.ndarray:
    """(4,) joint indices of :data:`SOLE_POINTS` in ``skeleton``."""
    return np.array([skeleton.index(n) for n in SOLE_POINTS])


def sole_points(joints) -> np.ndarray:
    """The sole points ``(T, 4, 3)`` of joints ``(T, J, 3)`` of the standard skeleton."""
    return np.asarray(joints, dtype=float)[:, sole_indices()]


def sole_heights(soles) -> np.ndarray:
    """(T, 4) height of each sole point above its floor level."""
    return np.asarray(soles, dtype=float)[..., 1] - SOLE_FLOOR_LEVELS


def floor_offsets(soles, softness: float = FLOOR_SOFTNESS) -> np.ndarray:
    """(T,) the vertical shift putting the (soft) lowest sole point of ``soles (T, 4, 3)`` on the floor."""
    h = sole_heights(soles)
    low = h.min(axis=1, keepdims=True)
    softmin = low[:, 0] - softness * np.log(np.exp(-(h - low) / softness).sum(axis=1))
    return -softmin


def point_speeds(soles, fps: float) -> np.ndarray:
    """(T, P) 3-d speed of each point of ``soles (T, P, 3)`` (central differences, one-sided at the
    ends), units / s."""
    soles = np.asarray(soles, dtype=float)
    if soles.shape[0] < 2:
        return np.zeros(soles.shape[:2])
    return np.linalg.norm(np.gradient(soles, axis=0), axis=-1) * fps


def clean_runs(mask, *, min_frames: int, max_gap: int) -> np.ndarray:
    """``mask (T, P)`` with gaps of at most ``max_gap`` frames inside a run closed, then runs shorter
    than ``min_frames`` dropped (per column)."""
    mask = np.asarray(mask, dtype=bool).copy()
    for p in range(mask.shape[1]):
        col = mask[:, p]
        for value, limit in ((False, max_gap), (True, min_frames - 1)):
            starts, stops = true_runs(col == value)
            for a, b in zip(starts, stops):
                inner = a > 0 and b < col.size       # a gap must lie between two runs
                if b - a <= limit and (value or inner):
                    col[a:b] = not value
    return mask


def detect_contacts(soles, fps: float, *, height: float = CONTACT_HEIGHT, speed: float = CONTACT_SPEED,
                    min_frames: int = MIN_CONTACT_FRAMES, max_gap: int = MAX_GAP_FRAMES) -> np.ndarray:
    """(T, 4) bool: each sole point of ``soles (T, 4, 3)`` standing (low and slow, see the module
    docstring).  ``min_frames`` and ``max_gap`` count frames at 30 fps (scaled to ``fps``)."""
    low = sole_heights(soles) <= height
    slow = point_speeds(soles, fps) <= speed
    scale = fps / 30.0
    return clean_runs(low & slow, min_frames=max(1, int(round(min_frames * scale))),
                      max_gap=int(round(max_gap * scale)))
