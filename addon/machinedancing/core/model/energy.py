# SPDX-License-Identifier: GPL-3.0-or-later
"""How much a window or a dance moves: window energy, energy kept, upper-body speed.

Two measures, one for the model's own space and one for what a viewer sees.

**Window energy** (standardised pose windows, what a vocabulary's GP works on):
the mean over consecutive grid samples of the squared change summed over the
dimensions,

    E(Y) = 1/(S−1) Σ_s Σ_d (Y[s+1, d] − Y[s, d])²          Y (S, d).

A vocabulary's generated window is its GP posterior mean; the **energy kept**
is E(posterior mean) / mean over members E(Y_m).  Averaging M windows whose
moves do not agree cancels their motion (two unrelated windows keep about half,
M of them about 1/M), and the posterior's smoothing and shrinkage take more:
a vocabulary that keeps little energy generates a still pose.

**Upper-body speed** (joints, MMD units per second): the mean over frames and
over the joints of :data:`UPPER_BODY_JOINTS` (neck, head, shoulders, arms,
elbows, wrists) of their speed *relative to センター*, so that travelling across
the stage does not count and arm work does.  :func:`window_speed_per_bar`
gives the same on the window grid in units per bar, for tempo-free comparison
of vocabularies (divide by a bar's duration in seconds for units per second).

Shapes: N windows, S grid samples, d dimensions, T frames, J joints.
"""
from __future__ import annotations

import numpy as np

__all__ = ["UPPER_BODY_JOINTS", "ROOT_JOINT", "window_energy", "energy_kept",
           "upper_body_speed", "window_speed_per_bar"]

#: The joints whose speed relative to the centre measures how much a dance moves.
UPPER_BODY_JOINTS = ("首", "頭", "左肩", "左腕", "左ひじ", "左手首", "右肩", "右腕", "右ひじ", "右手首")
#: The joint the speeds are taken relative to.
ROOT_JOINT = "センター"


def window_energy(windows) -> np.ndarray:
    """Energy of windows ``(..., S, d)`` (S ≥ 2) -> ``(...)``: mean squared step, summed over d."""
    y = np.asarray(windows, dtype=float)
    if y.ndim < 2 or y.shape[-2] < 2:
        raise ValueError(f"windows must be (..., S, d) with S >= 2, got {y.shape}")
    return np.mean(np.sum(np.diff(y, axis=-2) ** 2, axis=-1), axis=-1)


def energy_kept(generated, members, *, floor: float = 1e-12) -> float:
    """E(generated (S, d)) / mean over ``members (M, S, d)`` of E(member).

    ``floor`` guards members that do not move at all (the ratio of a still
    vocabulary is then E(generated) / floor, large when the generated window moves).
    """
    members = np.asarray(members, dtype=float)
    if members.ndim != 3 or members.shape[0] < 1:
        raise ValueError(f"members must be (M, S, d) with M >= 1, got {members.shape}")
    return float(window_energy(generated) / max(float(np.mean(window_energy(members))), floor))


def _upper_and_root(skeleton):
    if skeleton is None:
        from ..motion.skeleton import STANDARD as skeleton
    return np.array([skeleton.index(n) for n in UPPER_BODY_JOINTS]), skeleton.index(ROOT_JOINT)


def upper_body_speed(joints, fps: float, *, skeleton=None) -> float:
    """Mean speed (units / s) of the upper-body joints relative to the centre.

    Args:
        joints: (T, J, 3) world positions of ``skeleton``'s joints (default STANDARD), T ≥ 2.
        fps: frames per second.
    """
    joints = np.asarray(joints, dtype=float)
    if joints.ndim != 3 or joints.shape[0] < 2:
        raise ValueError(f"joints must be (T, J, 3) with T >= 2, got {joints.shape}")
    upper, root = _upper_and_root(skeleton)
    rel = joints[:, upper] - joints[:, root:root + 1]
    return float(np.mean(np.linalg.norm(np.diff(rel, axis=0), axis=2)) * fps)


def window_speed_per_bar(pose_windows, grid_step: float, *, skeleton=None) -> np.ndarray:
    """Upper-body speed of pose windows in units per bar: ``(N, S, 79)`` -> ``(N,)``.

    ``grid_step`` is the spacing of the window samples in bars (``1 / windows.CELLS_PER_BAR``).
    """
    if skeleton is None:
        from ..motion.skeleton import STANDARD as skeleton
    w = np.asarray(pose_windows, dtype=float)
    if w.ndim != 3 or w.shape[1] < 2:
        raise ValueError(f"pose windows must be (N, S, 79) with S >= 2, got {w.shape}")
    n, s, d = w.shape
    joints = skeleton.joints_from_pose(w.reshape(n * s, d)).reshape(n, s, -1, 3)
    upper, root = _upper_and_root(skeleton)
    rel = joints[:, :, upper] - joints[:, :, root:root + 1]
    return np.mean(np.linalg.norm(np.diff(rel, axis=1), axis=3), axis=(1, 2)) / float(grid_step)
