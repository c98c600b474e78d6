# SPDX-License-Identifier: GPL-3.0-or-later
"""MMD leg IK on a Blender rig: the IK target bones (足ＩＫ, つま先ＩＫ), their keys, the constraints on.

A rig has MMD leg IK (:func:`find_leg_ik`) when the bone playing each knee (ひざ) carries an IK
constraint on its own armature whose chain is the knee and the thigh (chain 2, the knee's tail
reaching the target bone), as mmd_tools sets up a PMX model's 足ＩＫ and as the standard armature
has it (:func:`.armature.create_standard_armature`); the bone playing each ankle (足首) may carry one
of one bone reaching つま先ＩＫ.  The target bones must hang from none of the bones a dance keys
(they stand in the world, as MMD's IK bones do under 全ての親).  Other rigs (Mixamo, Rigify's
deform bones, a BVH skeleton) have none, and their legs are keyed as FK.

An IK-keyed action on such a rig (:func:`target_curves`, :func:`ik_state_curves`) keys the target
bones where the MMD IK bones are (a VMD's or a planted dance's leg IK tracks: the same keys and
bezier curves, within :data:`.mmd_fcurves.LOCATION_TOLERANCE`, the bones unturned), the IK
constraints' influence (1 where MMD's IK is on; mmd_tools' ``mmd_ik_toggle`` too where it is
registered, which its VMD export reads) and the legs' FK rotations as what MMD's IK solved: Blender's
IK then starts from the solved legs and keeps them, so the pose is MMD's (ankles within 0.006 u on
WAVEFILE, knees within 1e-5 u at the median), and moving a target bone moves the foot.

Arrays: T frames; goals ``{MMD IK bone: (T, 3)}`` world positions in MMD's frame (MMD units).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import bpy

from ..core.motion import curves as mmd_curves
from ..core.motion import dance_keys, quat
from ..core.motion.skeleton import STANDARD
from .keyframes import FCurveKeys, rotation_path
from .mmd_fcurves import location_fcurves, rotation_fcurves

__all__ = ["CHAINS", "LegIK", "find_leg_ik", "target_locations", "goals_from_locations", "target_curves",
           "ik_state_curves"]

#: (MMD IK bone, the role whose bone carries its IK constraint, the constraint's chain length).
CHAINS = (("左足ＩＫ", "左ひざ", 2), ("右足ＩＫ", "右ひざ", 2),
          ("左つま先ＩＫ", "左足首", 1), ("右つま先ＩＫ", "右足首", 1))
#: The IK bones a rig must have for its legs to be keyed through IK.
REQUIRED = ("左足ＩＫ", "右足ＩＫ")


@dataclass(frozen=True)
class LegIK:
    """A rig's MMD leg IK.

    Attributes:
        targets: {MMD IK bone: rig bone}, the IK constraints' target bones (parents first).
        constraints: ((rig bone, constraint name, MMD IK bone), ...) the IK constraints.
    """

    targets: dict
    constraints: tuple

    @property
    def constraint_ids(self) -> set:
        """{(rig bone, constraint name)} of :attr:`constraints`."""
        return {(bone, name) for bone, name, _ in self.constraints}


def find_leg_ik(obj, retarget) -> LegIK | None:
    """The MMD leg IK of armature ``obj`` (mapped by ``retarget``, a :class:`.retarget.Retarget`), or
    None when it has none (see the module docstring)."""
    mapped = set(retarget.map.values())
    bones = obj.data.bones
    targets, constraints = {}, []
    for ik_bone, role, chain in CHAINS:
        owner = retarget.map.get(role)
        pb = obj.pose.bones.get(owner) if owner else None
        if pb is None:
            continue
        for c in pb.constraints:
            target = bones.get(c.subtarget) if c.type == "IK" and c.target == obj else None
            if (target is not None and c.chain_count == chain and c.use_tail and not c.mute
                    and not any(b.name in mapped for b in [target] + list(target.parent_recursive))):
                targets[ik_bone] = target.name
                constraints.append((owner, c.name, ik_bone))
                break
    if not all(name in targets for name in REQUIRED):
        return None
    return LegIK(targets, tuple(constraints))


def _target_parent(rig, bone: str, targets) -> str | None:
    """The nearest ancestor of rig ``bone`` among ``targets`` (rig bone names), or None."""
    i = rig.parents[rig.index(bone)]
    while i >= 0:
        if rig.names[i] in targets:
            return rig.names[i]
        i = rig.parents[i]
    return None


def target_locations(leg_ik: LegIK, retarget, goals, rotations=None) -> tuple[dict, dict]:
    """({rig bone: (T, 3) ``location``}, {rig bone: (T, 4) rotation basis x, y, z, w}) putting each
    target bone's head where its MMD IK bone's is (``goals``) and turning it as ``rotations`` ({MMD IK
    bone: (T, 4)} world rotations in MMD's frame; a bone absent is unturned, its children following
    its parent), the target bones' other ancestors at rest: a target bone hanging from another moves
    by the rest of its move, in its parent's turned frame."""
    rig = retarget.rig
    rotations = rotations or {}
    heads, turns = {}, {}
    for ik, bone in leg_ik.targets.items():
        i = rig.index(bone)
        heads[bone] = rig.rest_head[i] + retarget.armature_offsets(np.asarray(goals[ik], dtype=float)
                                                                    - STANDARD.rest_heads[STANDARD.index(ik)])
        if ik in rotations:
            turns[bone] = retarget.armature_rotations(np.asarray(rotations[ik], dtype=float))
    locations, bases = {}, {}
    for bone in sorted(heads, key=rig.index):                   # parents first
        i = rig.index(bone)
        parent = _target_parent(rig, bone, heads)
        if parent is None:
            rel = heads[bone] - rig.rest_head[i]
        else:
            rel = heads[bone] - heads[parent]
            if parent in turns:
                rel = quat.rotate(quat.conjugate(turns[parent]), rel)
            rel = rel - (rig.rest_head[i] - rig.rest_head[rig.index(parent)])
        locations[bone] = quat.rotate(quat.conjugate(rig.rest_rot[i]), rel)
        if bone in turns:
            own = turns[bone] if parent is None or parent not in turns else \
                quat.multiply(quat.conjugate(turns[parent]), turns[bone])
            bases[bone] = quat.multiply(quat.multiply(quat.conjugate(rig.rest_rot[i]), own), rig.rest_rot[i])
        elif parent in turns:
            turns[bone] = turns[parent]                          # (unturned: follows its parent)
    return locations, bases


def goals_from_locations(leg_ik: LegIK, retarget, locations, T: int, bases=None) -> tuple[dict, dict]:
    """The inverse of :func:`target_locations`: ({MMD IK bone: (T, 3) world head}, {MMD IK bone:
    (T, 4) world rotation}) of target bones keyed ``locations`` and ``bases`` ({rig bone: (T, 3)},
    {rig bone: (T, 4)}; a bone absent rests)."""
    rig = retarget.rig
    bases = bases or {}
    heads, turns = {}, {}
    for bone in sorted(leg_ik.targets.values(), key=rig.index):          # parents first
        i = rig.index(bone)
        loc = locations.get(bone)
        rel = np.zeros((T, 3)) if loc is None else quat.rotate(rig.rest_rot[i], loc)
        parent = _target_parent(rig, bone, leg_ik.targets.values())
        own = bases.get(bone)
        own = None if own is None else quat.multiply(quat.multiply(rig.rest_rot[i], quat.normalize(own)),
                                                     quat.conjugate(rig.rest_rot[i]))
        if parent is None:
            heads[bone] = rig.rest_head[i] + rel
            turns[bone] = own
        else:
            rel = rel + rig.rest_head[i] - rig.rest_head[rig.index(parent)]
            up = turns[parent]
            heads[bone] = heads[parent] + (rel if up is None else quat.rotate(up, rel))
            turns[bone] = own if up is None else (up if own is None else quat.multiply(up, own))
    goals, rotations = {}, {}
    for ik, bone in leg_ik.targets.items():
        goals[ik] = (retarget.mmd_offsets(heads[bone] - rig.rest_head[rig.index(bone)])
                     + STANDARD.rest_heads[STANDARD.index(ik)])
        if turns[bone] is not None:
            rotations[ik] = retarget.mmd_rotations(turns[bone])
    return goals, rotations


def target_curves(leg_ik: LegIK, retarget, tracks, T: int, *, frame_offset: float, goals=None,
                  turned: bool = False) -> list:
    """F-curve keys of the target bones playing MMD's leg IK ``tracks`` ({MMD IK bone:
    :class:`..core.motion.vmd.BoneTrack`}, VMD frames 0..T-1 on scene frames ``frame_offset + f``),
    each keyed where its track is, with its curves.  ``goals``: the IK bones' world heads (T, 3)
    where they are not the tracks' alone (a VMD moving them by 全ての親 or 足IK親 too); the tracks'
    by default.  ``turned``: the 足ＩＫ bones turn as their tracks do (a hand-made dance's, which
    turns its つま先ＩＫ about the ankle); otherwise every target bone is unturned (one key)."""
    frames = np.arange(T, dtype=float)
    names = [name for name, _, _ in dance_keys.LEG_IK_BONES]
    loc, rot = mmd_curves.sample_tracks([tracks.get(n) for n in names], frames)      # (T, 4, 3), (T, 4, 4)
    played = {n: loc[:, k] for k, n in enumerate(names)}
    rotations = {n: quat.make_continuous(rot[:, k], axis=0) for k, (n, _, parent) in
                 enumerate(dance_keys.LEG_IK_BONES) if turned and parent is None}
    goals = goals if goals is not None else dance_keys.ik_goals_from_locations(played, rotations)
    locations, bases = target_locations(leg_ik, retarget, goals, rotations)
    out = []
    for ik, bone in leg_ik.targets.items():
        more, _ = location_fcurves(bone, locations[bone], tracks.get(ik), played[ik], frame_offset=frame_offset)
        out += more
        if bone in bases:
            more, _ = rotation_fcurves([bone], [quat.make_continuous(bases[bone], axis=0)], [tracks.get(ik)],
                                       frame_offset=frame_offset)
            out += more
        else:
            out += [FCurveKeys(rotation_path(bone), k, bone, np.array([frame_offset]), np.array([v]), "CONSTANT")
                    for k, v in enumerate((1.0, 0.0, 0.0, 0.0))]
    return out


def ik_state_curves(obj, leg_ik: LegIK, frames, on) -> list:
    """Keys switching the leg IK constraints on and off: ``on`` ({MMD IK bone: (K,) bool}, or one
    bool for all) at scene ``frames (K,)``, constant between; the influence of each constraint, and
    mmd_tools' ``mmd_ik_toggle`` of its target bone where that property exists."""
    frames = np.atleast_1d(np.asarray(frames, dtype=float))
    out = []
    for bone, name, ik in leg_ik.constraints:
        state = on if isinstance(on, (bool, np.bool_)) else on[ik]
        values = np.broadcast_to(np.asarray(state, dtype=float), frames.shape)
        keep = np.r_[True, values[1:] != values[:-1]]
        owner = bpy.utils.escape_identifier(bone)
        path = f'pose.bones["{owner}"].constraints["{bpy.utils.escape_identifier(name)}"].influence'
        out.append(FCurveKeys(path, 0, bone, frames[keep], values[keep], "CONSTANT"))
        target = leg_ik.targets[ik]
        if hasattr(obj.pose.bones[target], "mmd_ik_toggle"):
            path = f'pose.bones["{bpy.utils.escape_identifier(target)}"].mmd_ik_toggle'
            out.append(FCurveKeys(path, 0, target, frames[keep], values[keep], "CONSTANT"))
    return out
