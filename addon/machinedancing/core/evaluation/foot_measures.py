# SPDX-License-Identifier: GPL-3.0-or-later
"""How a dance's feet meet the floor: skating, planted share, floor penetration and EDGE's PFC.

Every measure takes the four sole points ``soles (T, 4, 3)`` (the ankles and toes, in
:data:`..motion.foot_contact.SOLE_POINTS` order: left ankle, left toe, right ankle, right toe) and
the centre ``root (T, 3)``, MMD units (u ≈ 8 cm, +Y up, the floor at y = 0), at ``fps``.

* **Report skating** (:func:`.metrics.foot_skating`, the report's own column): a point is in
  contact while within ``metrics.CONTACT_HEIGHT`` (0.5 u) of its rest height and at most
  ``metrics.CONTACT_SPEED`` (12.5 u/s) fast; the horizontal distance slid in contact per second of
  dance, mean over the points.
* **Planted** (issue 21's measure): a point is planted on a frame step while within
  :data:`PLANTED_HEIGHT` (0.3 u) of its own floor level, its 5th-percentile height over the
  dance, at both ends, and slower than :data:`PLANTED_SPEED` (5 u/s, 3-d).  *Planted share*: the
  share of (point, step) pairs planted; *skating*: the mean horizontal speed while planted (u/s).
* **Floor penetration**: the 5th percentile over frames of the lower toe's height (u; the toe's
  rest height is the floor): how far the feet dip through the floor.
* **PFC**, the physical foot contact score of EDGE (Tseng et al. 2023, ``eval/eval_pfc.py``), on
  consecutive 5-second clips: per frame, the root's acceleration (its upward part clamped at 0:
  the body may be pushed up, not pulled down) as a share of the clip's largest, times each foot's
  slower point's horizontal displacement per frame (metres, the ankle or the toe) for both feet;
  the clip's mean, averaged over clips, × 10,000.  A body that accelerates while neither foot
  stands scores high; EDGE reports 1.33 for AIST++'s real dances (SMPL, 30 fps).  Here the root
  is the centre and positions are turned into metres (0.08 m per MMD unit) at 30 fps, so the
  figure means what EDGE's does (our skeleton's sole points are not SMPL's: compare dances with
  each other, not across papers).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import metrics
from ..motion.foot_contact import SOLE_FLOOR_LEVELS, SOLE_POINTS, sole_indices

__all__ = ["PLANTED_HEIGHT", "PLANTED_SPEED", "PFC_CLIP_SECONDS", "PFC_FPS", "METRES_PER_UNIT", "FootMeasures",
           "foot_measures", "joint_foot_measures", "planted", "lower_toe_p5", "pfc"]

#: A point is planted while within this of its own floor level (MMD units) ...
PLANTED_HEIGHT = 0.3
#: ... and slower than this (MMD units / s).
PLANTED_SPEED = 5.0
#: PFC: clips of this many seconds (EDGE's), sampled at this rate, positions in metres.
PFC_CLIP_SECONDS = 5.0
PFC_FPS = 30.0
METRES_PER_UNIT = 0.08
_TOES = [SOLE_POINTS.index("左つま先"), SOLE_POINTS.index("右つま先")]
#: The report skating's sole points in :data:`.metrics.SOLE_JOINTS` order, as indices into SOLE_POINTS.
_REPORT_ORDER = [SOLE_POINTS.index(n) for n, _ in metrics.SOLE_JOINTS]


@dataclass(frozen=True)
class FootMeasures:
    """The measures of the module docstring for one dance."""

    report_skating: float       # u/s
    report_contact: float       # share of (point, step) pairs in the report's contact
    skating: float              # u/s, mean horizontal speed while planted
    planted_share: float
    lower_toe_p5: float         # u
    pfc: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _check(soles, root=None):
    soles = np.asarray(soles, dtype=float)
    if soles.ndim != 3 or soles.shape[1:] != (4, 3) or soles.shape[0] < 3:
        raise ValueError(f"soles must be (T, 4, 3) with T >= 3, got {soles.shape}")
    if root is not None:
        root = np.asarray(root, dtype=float)
        if root.shape != (soles.shape[0], 3):
            raise ValueError(f"root must be ({soles.shape[0]}, 3), got {root.shape}")
    return soles, root


def planted(soles, fps: float) -> tuple[float, float]:
    """(skating u/s, planted share) of ``soles (T, 4, 3)`` (the module docstring's planted measure)."""
    soles, _ = _check(soles)
    y = soles[:, :, 1]
    level = np.percentile(y, 5, axis=0)
    low = np.abs(y - level) <= PLANTED_HEIGHT                                   # (T, 4)
    step = np.diff(soles, axis=0)
    speed = np.linalg.norm(step, axis=-1) * fps
    on = low[:-1] & low[1:] & (speed < PLANTED_SPEED)
    horizontal = np.hypot(step[..., 0], step[..., 2]) * fps
    return (float(horizontal[on].mean()) if on.any() else 0.0), float(on.mean())


def lower_toe_p5(soles) -> float:
    """The 5th percentile over frames of the lower toe's height above the floor (MMD units)."""
    soles, _ = _check(soles)
    toes = soles[:, _TOES, 1] - SOLE_FLOOR_LEVELS[_TOES]
    return float(np.percentile(toes.min(axis=1), 5))


def pfc(soles, root, fps: float) -> float:
    """EDGE's physical foot contact score of ``soles (T, 4, 3)`` and ``root (T, 3)`` (module docstring)."""
    soles, root = _check(soles, root)
    if abs(fps - PFC_FPS) > 1e-6:          # EDGE's per-frame displacements and accelerations are at 30 fps
        t = np.arange(soles.shape[0]) / fps
        t30 = np.arange(0.0, t[-1] + 1e-9, 1.0 / PFC_FPS)
        soles = np.stack([np.stack([np.interp(t30, t, soles[:, p, c]) for c in range(3)], -1) for p in range(4)], 1)
        root = np.stack([np.interp(t30, t, root[:, c]) for c in range(3)], -1)
    soles = soles * METRES_PER_UNIT
    root = root * METRES_PER_UNIT
    clip = int(round(PFC_CLIP_SECONDS * PFC_FPS))
    scores = []
    for start in range(0, max(soles.shape[0] - clip + 1, 1), clip):
        s, r = soles[start:start + clip], root[start:start + clip]
        if s.shape[0] < 3:
            break
        v = np.diff(r, axis=0) * PFC_FPS
        a = np.diff(v, axis=0) * PFC_FPS                                        # (S-2, 3)
        a[:, 1] = np.maximum(a[:, 1], 0.0)
        a = np.linalg.norm(a, axis=-1)
        if a.max() <= 0:
            scores.append(0.0)
            continue
        a = a / a.max()
        foot_v = np.hypot(*(s[2:, :, c] - s[1:-1, :, c] for c in (0, 2)))        # (S-2, 4) metres per frame
        left = np.minimum(foot_v[:, 0], foot_v[:, 1])
        right = np.minimum(foot_v[:, 2], foot_v[:, 3])
        scores.append(float(np.mean(left * right * a)))
    return float(np.mean(scores)) * 10000.0


def foot_measures(soles, root, fps: float) -> FootMeasures:
    """Every measure of the module docstring for ``soles (T, 4, 3)`` and ``root (T, 3)`` at ``fps``."""
    soles, root = _check(soles, root)
    report = metrics.foot_skating(soles[:, _REPORT_ORDER], fps, np.arange(4),
                                  [h for _, h in metrics.SOLE_JOINTS])
    skating, share = planted(soles, fps)
    return FootMeasures(report_skating=report.per_second, report_contact=report.contact_fraction,
                        skating=skating, planted_share=share, lower_toe_p5=lower_toe_p5(soles),
                        pfc=pfc(soles, root, fps))


def joint_foot_measures(joints, fps: float, names=None) -> FootMeasures:
    """:func:`foot_measures` of joints ``(T, J, 3)``: the standard skeleton's (``names`` None) or those
    named ``names (J,)`` (e.g. the evaluation's body joints)."""
    joints = np.asarray(joints, dtype=float)
    if names is None:
        idx, root = sole_indices(), 0
    else:
        names = list(names)
        idx, root = [names.index(n) for n in SOLE_POINTS], names.index("センター")
    return foot_measures(joints[:, idx], joints[:, root], fps)
