# SPDX-License-Identifier: GPL-3.0-or-later
"""How different two moves look: the mean distance of the body's joints over a bar, in MMD units.

A bar of a move is its body joints (``evaluation`` and generation use the same FK joints of the
79-d pose: ``skeleton.joints_from_pose``) at S samples over the bar, each bar's mean horizontal
position of センター removed (where on the floor a move is danced does not make it another move).
The distance of two bars is the mean over samples and joints of the joints' Euclidean distance.

:func:`vocabulary_distance` gives it for every two vocabularies of a model: the bar part
(t ∈ [0, 1)) of their posterior-mean windows.  Shapes: N bars, S samples, J joints.
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton import STANDARD

__all__ = ["BAR_SAMPLES", "centred_bar_joints", "bar_distances", "vocabulary_distance"]

#: Samples per bar of a move (1/8 of a beat).
BAR_SAMPLES = 32
_CENTRE = STANDARD.index("センター")


def centred_bar_joints(joints: np.ndarray) -> np.ndarray:
    """``joints (N, S, J, 3)`` with each bar's mean horizontal (x, z) position of センター removed."""
    j = np.asarray(joints, dtype=float)
    shift = j[:, :, _CENTRE, :].mean(axis=1)                      # (N, 3)
    shift[:, 1] = 0.0
    return j - shift[:, None, None, :]


def bar_distances(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """(N_a, N_b) mean per-sample, per-joint distance of centred bars ``a (N_a, S, J, 3)`` and ``b``
    (default ``a``); see :func:`centred_bar_joints`."""
    a = centred_bar_joints(a).reshape(len(a), -1, 3)
    b = a if b is None else centred_bar_joints(b).reshape(len(b), -1, 3)
    out = np.empty((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):                                   # (N_b, S·J) at a time: modest memory
        out[i] = np.linalg.norm(b - a[i][None], axis=2).mean(axis=1)
    return out


def vocabulary_distance(model, vocabularies: np.ndarray) -> np.ndarray:
    """(K, K) distance of the bar parts of ``model``'s posterior-mean windows for the listed
    ``vocabularies`` (int indices); 0 elsewhere."""
    t = (np.arange(BAR_SAMPLES) + 0.5) / BAR_SAMPLES
    vocabularies = np.asarray(vocabularies, dtype=np.int64)
    poses = np.stack([model.window_poses(int(v), t) for v in vocabularies])        # (V, S, 79)
    joints = STANDARD.joints_from_pose(poses.reshape(-1, poses.shape[-1])).reshape(
        poses.shape[0], BAR_SAMPLES, -1, 3)
    out = np.zeros((model.n_vocab, model.n_vocab))
    out[np.ix_(vocabularies, vocabularies)] = bar_distances(joints)
    return out
