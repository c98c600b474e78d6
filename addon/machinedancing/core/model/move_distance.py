# SPDX-License-Identifier: GPL-3.0-or-later
"""How different two moves look: the mean distance of the body's joints, in MMD units.

A move (a window or a bar of a dance) is its body joints (the bones FK moves: every bone of the
skeleton but the IK targets, :func:`body_joint_indices`; :func:`pose_body_joints` of the 79-d pose)
at S samples, each move's mean horizontal position of センター removed (where on the floor a move is
danced does not make it another move; :func:`center_windows`).  The distance of two moves is the mean
over samples and joints of the joints' Euclidean distance (:func:`window_distances`); under
:data:`COPY_DISTANCE` one is a copy of the other.

Training (copies among a vocabulary's members), generation (:func:`vocabulary_distance`: similar music,
similar moves) and evaluation (novelty, copies, the structure measure) share these.
Shapes: N, M moves, S samples, J joints.
"""
from __future__ import annotations

import numpy as np

__all__ = ["COPY_DISTANCE", "BAR_SAMPLES", "body_joint_indices", "pose_body_joints", "center_windows",
           "window_distances", "vocabulary_distance"]

#: A window nearer than this (MMD units, mean joint distance after centring; ≈ 4 mm) to
#: another is a copy of it.
COPY_DISTANCE = 0.05
#: Samples per bar of a move (1/8 of a beat).
BAR_SAMPLES = 32


def body_joint_indices(skeleton=None) -> np.ndarray:
    """Indices of the bones FK moves (every bone but the IK targets) of ``skeleton`` (default STANDARD)."""
    if skeleton is None:
        from ..motion.skeleton import STANDARD as skeleton
    ik = {c.ik_bone for c in skeleton.ik_chains}
    ik |= {n for n in skeleton.names if "ＩＫ" in n or n.upper().endswith("IK")}
    return np.array([j for j, n in enumerate(skeleton.names) if n not in ik], dtype=int)


def pose_body_joints(pose, skeleton=None) -> np.ndarray:
    """FK joints of the body bones (:func:`body_joint_indices`) of poses ``(..., 79)`` ->
    ``(..., J_body, 3)`` (``skeleton`` default STANDARD)."""
    if skeleton is None:
        from ..motion.skeleton import STANDARD as skeleton
    body = body_joint_indices(skeleton)
    pose = np.asarray(pose, dtype=float)
    flat = pose.reshape(-1, pose.shape[-1])
    return skeleton.joints_from_pose(flat)[:, body].reshape(pose.shape[:-1] + (body.size, 3))


def center_windows(windows, root_index: int = 0) -> np.ndarray:
    """Windows ``(N, S, J, 3)`` moved so each window's mean horizontal root position is at x = z = 0
    (``root_index``: センター, the first body joint)."""
    w = np.asarray(windows, dtype=float)
    if w.ndim != 4 or w.shape[3] != 3:
        raise ValueError(f"windows must be (N, S, J, 3), got {w.shape}")
    out = w.copy()
    shift = w[:, :, root_index, :].mean(axis=1)  # (N, 3)
    out[..., 0] -= shift[:, None, None, 0]
    out[..., 2] -= shift[:, None, None, 2]
    return out


def window_distances(a, b, *, root_index: int = 0, centred: bool = False) -> np.ndarray:
    """(N, M) mean per-sample, per-joint Euclidean distance between windows ``a (N,S,J,3)`` and ``b (M,S,J,3)``
    (each centred first, :func:`center_windows`, unless ``centred``)."""
    if not centred:
        a = center_windows(a, root_index)
        b = center_windows(b, root_index)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape[1:] != b.shape[1:]:
        raise ValueError(f"windows must share (S, J, 3): {a.shape} vs {b.shape}")
    out = np.empty((a.shape[0], b.shape[0]))
    for i in range(a.shape[0]):
        out[i] = np.linalg.norm(b - a[i][None], axis=3).mean(axis=(1, 2))
    return out


def vocabulary_distance(model, vocabularies: np.ndarray) -> np.ndarray:
    """(K, K) distance of the bar parts (t ∈ [0, 1), :data:`BAR_SAMPLES` samples) of ``model``'s
    posterior-mean windows for the listed ``vocabularies`` (int indices); 0 elsewhere."""
    t = (np.arange(BAR_SAMPLES) + 0.5) / BAR_SAMPLES
    vocabularies = np.asarray(vocabularies, dtype=np.int64)
    poses = np.stack([model.window_poses(int(v), t) for v in vocabularies])        # (V, S, 79)
    out = np.zeros((model.n_vocab, model.n_vocab))
    out[np.ix_(vocabularies, vocabularies)] = window_distances(pose_body_joints(poses), pose_body_joints(poses))
    return out
