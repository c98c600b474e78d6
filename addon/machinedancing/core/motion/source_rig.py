# SPDX-License-Identifier: GPL-3.0-or-later
"""The MMD source rig a VMD is baked on (:mod:`.bake`): the standard skeleton plus the semi-standard bones.

The source rig is the standard skeleton plus the semi-standard bones a VMD may
key and that move the 20 pose bones or the legs (the positions are those the
PMX Editor's semi-standard-bone plugin gives the standard model):

======================  =========================================  ====================================
bone                    place in the hierarchy, rest head          folded into
======================  =========================================  ====================================
全ての親                 root of every root bone, (0, 0, 0)          上半身, 下半身 and the IK bones
センター                 child of 全ての親                            上半身, 下半身 (rotation); the pose's
                                                                   position
グルーブ                 between センター and its children,           上半身, 下半身
                        センター + (0, 0.2, 0)
腰                      between グルーブ and 上半身 / 下半身,         上半身, 下半身; the legs undo it
                        (0, 0.4 y(下半身) + 0.6 y(足), 0.02 y(下半身))
腰キャンセル左/右         between 下半身 and 足, at 足; turns by the    足
                        inverse of 腰's rotation
左足IK親 / 右足IK親       between 全ての親 and 足ＩＫ, at 足ＩＫ with y=0  the IK goals
左腕捩 / 右腕捩           between 腕 and ひじ, half way               腕
左手捩 / 右手捩           between ひじ and 手首, half way              ひじ
======================  =========================================  ====================================
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .skeleton import POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD, Skeleton

__all__ = ["SourceRig", "source_rig", "MOVABLE_BONES"]


#: Bones whose VMD translations apply (the movable bones of the standard model and its extras).
MOVABLE_BONES = frozenset({"全ての親", "センター", "グルーブ", "左足IK親", "右足IK親",
                           "左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ"})


@dataclass(frozen=True)
class SourceRig:
    """The MMD rig a VMD is played on: ``skeleton`` plus the extra bones folded away.

    Attributes:
        rig: the source bones as a :class:`.skeleton.Skeleton` (parents first).
        pose_skeleton: the skeleton the pose is folded onto.
        cancels: (bone index, index of the bone whose local rotation it undoes).
        twist_axes: (bone index, unit fixed axis (3,)) of the twist bones.
        frame_bone: for each pose-skeleton bone, the rig bone whose world rotation
            is that bone's world rotation in the pose (the bone itself, or the
            twist bone folded into it).
        rig_index: for each pose-skeleton bone, its index in ``rig``.
        movable: (Jr,) bool, the bones whose translations apply.
    """

    rig: Skeleton
    pose_skeleton: Skeleton
    cancels: tuple[tuple[int, int], ...]
    twist_axes: tuple[tuple[int, np.ndarray], ...]
    frame_bone: np.ndarray
    rig_index: np.ndarray
    movable: np.ndarray

    @cached_property
    def pose_rotation_plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rig bones of the pose's 19 rotations: ``(own (19,), parent (R,), relative (R,))``, the
        rig bone whose world rotation each takes, and for the pose bones taken relative to a parent
        (all but the centre's children and roots) their indices among the 19 and the rig bone of
        that parent."""
        skel = self.pose_skeleton
        centre = skel.index(POSE_POSITION_BONE)
        own, parent, relative = [], [], []
        for k, name in enumerate(POSE_ROTATION_BONES):
            j = skel.index(name)
            p = skel.parents[j]
            own.append(self.frame_bone[j])
            if p >= 0 and p != centre:
                relative.append(k)
                parent.append(self.frame_bone[p])
        return np.array(own), np.array(parent, dtype=np.int64), np.array(relative, dtype=np.int64)


def source_rig(skeleton: Skeleton = STANDARD) -> SourceRig:
    """The source rig built around ``skeleton`` (extra bones where their neighbours exist)."""
    names = list(skeleton.names)
    parents = [None if p < 0 else names[p] for p in skeleton.parents]
    heads = {n: np.asarray(h, dtype=float) for n, h in zip(names, skeleton.rest_heads)}
    parent = dict(zip(names, parents))
    extra: list[tuple[str, str | None, np.ndarray]] = []   # (name, parent, head), in insertion order
    insert_parent: dict[str, str] = {}                       # bone -> new parent
    cancels: list[tuple[str, str]] = []
    twists: list[tuple[str, str, str]] = []                  # (twist, from, to)
    fold_into_parent: dict[str, str] = {}                    # pose bone -> twist bone that is its frame

    def has(n):
        return n in heads

    def add(name, parent_name, head):
        extra.append((name, parent_name, np.asarray(head, dtype=float)))
        heads[name] = np.asarray(head, dtype=float)

    # 全ての親 above every root
    add("全ての親", None, (0.0, 0.0, 0.0))
    for n in names:
        if parent[n] is None:
            insert_parent[n] = "全ての親"
    # グルーブ and 腰 between センター and its children
    if has("センター"):
        centre_children = [n for n in names if parent[n] == "センター"]
        add("グルーブ", "センター", heads["センター"] + np.array([0.0, 0.2, 0.0]))
        body_parent = "グルーブ"
        if has("下半身") and has("右足"):
            lb, leg = heads["下半身"], heads["右足"]
            add("腰", "グルーブ", (0.0, 0.4 * lb[1] + 0.6 * leg[1], 0.02 * lb[1]))
            body_parent = "腰"
        for n in centre_children:
            insert_parent[n] = body_parent
        if body_parent == "腰":
            for side in "左右":
                leg = side + "足"
                if has(leg) and parent[leg] == "下半身":
                    cancel = f"腰キャンセル{side}"
                    add(cancel, "下半身", heads[leg])
                    insert_parent[leg] = cancel
                    cancels.append((cancel, "腰"))
    for side in "左右":
        leg_ik = side + "足ＩＫ"
        if has(leg_ik) and parent[leg_ik] is None:
            h = heads[leg_ik]
            add(side + "足IK親", "全ての親", (h[0], 0.0, h[2]))
            insert_parent[leg_ik] = side + "足IK親"
        for twist, a, b in ((side + "腕捩", side + "腕", side + "ひじ"),
                            (side + "手捩", side + "ひじ", side + "手首")):
            if has(a) and has(b) and parent[b] == a:
                add(twist, a, 0.5 * (heads[a] + heads[b]))
                insert_parent[b] = twist
                twists.append((twist, a, b))
                fold_into_parent[a] = twist

    # order: every bone after its parent (original order, each extra just before its first child)
    rig_parent = dict(parent)
    rig_parent.update(insert_parent)
    for name, p, _ in extra:
        rig_parent[name] = p
    order: list[str] = []
    placed: set[str] = set()

    def place(n):
        if n in placed:
            return
        p = rig_parent[n]
        if p is not None:
            place(p)
        placed.add(n)
        order.append(n)

    for name, _, _ in extra:
        if name == "全ての親":
            place(name)
    for n in names:
        place(n)
    for name, _, _ in extra:
        place(name)
    index = {n: i for i, n in enumerate(order)}
    rig = Skeleton(
        names=tuple(order), names_en=tuple(order),
        parents=np.array([-1 if rig_parent[n] is None else index[rig_parent[n]] for n in order]),
        rest_heads=np.array([heads[n] for n in order]),
        ik_chains=skeleton.ik_chains)
    twist_axes = []
    for twist, a, b in twists:
        axis = heads[b] - heads[a]
        twist_axes.append((index[twist], axis / np.linalg.norm(axis)))
    return SourceRig(
        rig=rig, pose_skeleton=skeleton,
        cancels=tuple((index[c], index[s]) for c, s in cancels),
        twist_axes=tuple(twist_axes),
        frame_bone=np.array([index[fold_into_parent.get(n, n)] for n in names]),
        rig_index=np.array([index[n] for n in names]),
        movable=np.array([n in MOVABLE_BONES for n in order]))


_RIG_CACHE: dict[int, SourceRig] = {}


def _rig_for(skeleton: Skeleton) -> SourceRig:
    key = id(skeleton)
    rig = _RIG_CACHE.get(key)
    if rig is None or rig.pose_skeleton is not skeleton:
        rig = _RIG_CACHE[key] = source_rig(skeleton)
    return rig
