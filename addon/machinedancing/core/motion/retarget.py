# SPDX-License-Identifier: GPL-3.0-or-later
"""Retargeting math shared by the Blender side (any armature) and the BVH converter (any capture).

Both move motion between the standard MMD skeleton and another skeleton by
**world direction and twist**: each mapped bone of the other skeleton and its
standard role turn by the same world rotation, up to a fixed rest alignment
``A`` (:func:`rest_alignment`) that carries the other bone's rest direction onto
the standard bone's (so a T-pose arm drives MMD's A-pose arm, and any bone roll
is absorbed).  Written as world rotations relative to each skeleton's own rest,
``W_role = Δ_bone · A⁻¹`` where ``Δ_bone`` is the other bone's world rotation
from its rest; the standard bone then points where the other bone points.

The two skeletons' facings are matched once, from rest joints
(:func:`body_rotation`: up = legs' midpoint -> head, left = right -> left of
legs and arms), so a figure stored lying down or facing another way still maps
onto the standard one standing, facing -Z.

:func:`pose_from_world_rotations` turns world rotations of the roles into the
79-d pose (local rotations; roles without a source hang from their parent).

Arrays: T frames, J = 26 standard joints; quaternions x, y, z, w; MMD frame
(left-handed, +Y up, the model faces -Z, MMD units).
"""
from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import POSE_DIM, POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

__all__ = ["LIMB_ROLES", "TORSO_ALIGNED_ROLES", "BODY_FRAME_ROLES", "STANDARD_TAILS",
           "standard_rest_directions", "standard_leg_length", "body_frame", "body_rotation",
           "rest_alignment", "rest_alignments", "pose_to_world", "pose_from_world_rotations"]

#: Roles whose rest direction is always matched to the standard bone's.
LIMB_ROLES = tuple(s + b for s in "左右" for b in ("肩", "腕", "ひじ", "手首", "足", "ひざ", "足首"))
#: Torso roles matched too when their rest directions are within 60° (else the roll is the bone's own).
TORSO_ALIGNED_ROLES = ("上半身", "上半身2", "首", "頭")
_TORSO_ALIGN_COS = float(np.cos(np.radians(60.0)))
#: Roles whose rest joints define a skeleton's body frame (see :func:`body_frame`).
BODY_FRAME_ROLES = ("頭", "左足", "右足", "左腕", "右腕")


def _standard_tails() -> np.ndarray:
    """(J, 3) tail of each standard bone in MMD units: its main child's head, or a short extension."""
    heads = STANDARD.rest_heads
    h = {n: heads[i] for i, n in enumerate(STANDARD.names)}
    tails = {}
    main_child = {
        "上半身": "上半身2", "上半身2": "首", "首": "頭",
        "左肩": "左腕", "左腕": "左ひじ", "左ひじ": "左手首",
        "右肩": "右腕", "右腕": "右ひじ", "右ひじ": "右手首",
        "左足": "左ひざ", "左ひざ": "左足首", "左足首": "左つま先",
        "右足": "右ひざ", "右ひざ": "右足首", "右足首": "右つま先",
    }
    for bone, child in main_child.items():
        tails[bone] = h[child]
    tails["センター"] = h["センター"] + np.array([0.0, -1.2, 0.0])
    tails["頭"] = h["頭"] + np.array([0.0, 1.7, 0.0])
    tails["下半身"] = 0.5 * (h["左足"] + h["右足"])
    for side in "左右":
        elbow, wrist = h[side + "ひじ"], h[side + "手首"]
        tails[side + "手首"] = wrist + 0.45 * (wrist - elbow)
        tails[side + "つま先"] = h[side + "つま先"] + np.array([0.0, 0.0, -0.8])
        tails[side + "つま先ＩＫ"] = h[side + "つま先ＩＫ"] + np.array([0.0, -1.0, 0.0])
        # the leg IK bones point straight ahead, as a PMX model's do: their local axes are the
        # model's, so that per-axis VMD curves of their locations stay per-axis in Blender (mmd_tools
        # turns each VMD channel's curve into the F-curve of the bone axis nearest it)
        tails[side + "足ＩＫ"] = h[side + "足ＩＫ"] + np.array([0.0, 0.0, -2.0])
    return np.array([tails[n] for n in STANDARD.names])


#: (J, 3) rest tails of the standard bones, MMD units (the Blender armature's bone tails).
STANDARD_TAILS = _standard_tails()


def standard_rest_directions() -> np.ndarray:
    """(J, 3) unit head -> tail direction of each standard bone at rest, MMD frame."""
    d = STANDARD_TAILS - STANDARD.rest_heads
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def standard_leg_length() -> float:
    """Thigh + shin of the standard skeleton (左足 -> 左ひざ -> 左足首), MMD units."""
    h = STANDARD.rest_heads
    i, k, a = STANDARD.index("左足"), STANDARD.index("左ひざ"), STANDARD.index("左足首")
    return float(np.linalg.norm(h[k] - h[i]) + np.linalg.norm(h[a] - h[k]))


def body_frame(points: dict) -> np.ndarray:
    """(4,) rotation taking X, Y, Z onto a figure's body axes: left, up × left, up.

    Up = the legs' midpoint -> the head; left = right -> left of the legs plus the arms,
    made orthogonal to up.

    Args:
        points: role -> (3,) rest position, for :data:`BODY_FRAME_ROLES`.
    """
    up = points["頭"] - 0.5 * (points["左足"] + points["右足"])
    left = points["左足"] - points["右足"] + points["左腕"] - points["右腕"]
    up = up / np.linalg.norm(up)
    left = left - np.dot(left, up) * up
    left = left / np.linalg.norm(left)
    m = np.stack([left, np.cross(up, left), up], axis=-1)   # columns: images of X, Y, Z
    return quat.from_matrix(m)


def body_rotation(source_points: dict, target_points: dict) -> np.ndarray:
    """(4,) rotation carrying the target figure's body frame onto the source figure's.

    Both point sets in the same axes convention (e.g. both MMD, or both Blender).
    """
    return quat.multiply(body_frame(source_points), quat.conjugate(body_frame(target_points)))


def rest_alignment(role: str, own_direction: np.ndarray, standard_direction: np.ndarray) -> np.ndarray:
    """(4,) the rest alignment A of one bone: the shortest rotation carrying its rest direction onto
    the standard bone's (both (3,) in one frame), for limbs always, for the torso when they are within
    60°; otherwise the identity."""
    return rest_alignments([role], np.asarray(own_direction, dtype=float)[None],
                           np.asarray(standard_direction, dtype=float)[None])[0]


def rest_alignments(roles, own_directions: np.ndarray, standard_directions: np.ndarray) -> np.ndarray:
    """(n, 4) :func:`rest_alignment` of n bones at once: ``roles`` (n,), directions (n, 3)."""
    own = np.asarray(own_directions, dtype=float).reshape(-1, 3)
    target = np.asarray(standard_directions, dtype=float).reshape(-1, 3)
    n_own, n_target = np.linalg.norm(own, axis=-1), np.linalg.norm(target, axis=-1)
    usable = (n_own >= 1e-12) & (n_target >= 1e-12)
    cos = np.clip(np.sum(own * target, axis=-1) / np.where(usable, n_own * n_target, 1.0), -1.0, 1.0)
    limb = np.array([r in LIMB_ROLES for r in roles], dtype=bool)
    torso = np.array([r in TORSO_ALIGNED_ROLES for r in roles], dtype=bool)
    aligned = usable & (limb | (torso & (cos > _TORSO_ALIGN_COS)))
    out = quat.identity((own.shape[0],))
    if aligned.any():
        out[aligned] = quat.rotation_between(own[aligned], target[aligned])
    return out


def pose_to_world(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MMD world rotations (T, J, 4) and heads (T, J, 3) of 79-d poses (T, 79)."""
    rot, trans = STANDARD.pose_to_local(pose)
    heads, world = STANDARD.forward_kinematics(rot, trans)
    return world, heads


def pose_from_world_rotations(world_by_role: dict, centre_offset: np.ndarray) -> np.ndarray:
    """79-d poses from world rotations of the standard roles.

    Args:
        world_by_role: role -> (T, 4) world rotation (MMD frame, relative to the standard rest).
            A role absent takes its parent's world rotation (its local rotation is the identity);
            センター's rotation is never used (it lives in its children, 上半身 and 下半身).
        centre_offset: (T, 3) the centre's translation from its rest head, MMD units.

    Returns:
        (T, 79) poses, each bone's quaternion signs continuous over time.
    """
    centre_offset = np.asarray(centre_offset, dtype=float)
    T = centre_offset.shape[0]
    world = {}
    for j, name in enumerate(STANDARD.names):
        if name == POSE_POSITION_BONE:
            world[name] = quat.identity((T,))
        elif name in world_by_role:
            world[name] = np.asarray(world_by_role[name], dtype=float)
        else:
            p = STANDARD.parents[j]
            world[name] = world[STANDARD.names[p]] if p >= 0 else quat.identity((T,))
    pose = np.zeros((T, POSE_DIM))
    pose[:, :3] = centre_offset
    for k, name in enumerate(POSE_ROTATION_BONES):
        p = STANDARD.parents[STANDARD.index(name)]
        parent_world = world[STANDARD.names[p]] if p >= 0 else quat.identity((T,))
        local = quat.normalize(quat.multiply(quat.conjugate(parent_world), world[name]))
        pose[:, pose_rotation_slice(k)] = quat.make_continuous(local, axis=0)
    return pose
