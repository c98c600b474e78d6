# SPDX-License-Identifier: GPL-3.0-or-later
"""Any humanoid armature: find its bones, and move MMD poses onto it through each bone's rest.

Bone names (:func:`auto_map`): the Japanese MMD names (``左腕``, also ``腕.L``),
mmd_tools' / PMX English names (``Arm.L``, ``arm_L``, ``UpperBody``), Mixamo
(``mixamorig:LeftArm``), Rigify deform bones (``DEF-upper_arm.L``), VRM humanoid
names (``leftUpperArm``, VRoid's ``J_Bip_L_UpperArm``) and common ``.L``/``.R``
names (``upper_arm.L``, ``forearm_R``, ``thigh.L``...).  The family matching the
most bones wins and the others fill its gaps.  Required roles (hips, spine,
head, arms, elbows, legs, knees) must be found; 上半身2 (chest), centre,
neck, shoulders, wrists and ankles are optional: a missing 上半身2 is folded
into 上半身, a missing centre puts the translation on the hips bone.

Retargeting (:class:`Retarget`) works on world-space bone rotations, not raw
local quaternions.  For each frame it takes the MMD skeleton's world rotations
``W_j`` (each relative to MMD's rest; MMD's rest is the identity) and its
joint heads, converts them to Blender's frame (:mod:`.armature`), and gives each
mapped rig bone the world orientation ``W_role · A_bone · R_bone``: ``R_bone`` is
the bone's rest orientation, ``A_bone`` the shortest rotation carrying the
bone's rest direction onto the MMD bone's rest direction (so a T-pose rig's arms
go where MMD's A-pose arms are, and any roll or bone axis is absorbed).  Local
pose values then follow from Blender's own rule
``pose = parent_pose · parent_rest⁻¹ · rest · basis`` walked down the rig's
hierarchy (bones between mapped ones stay at rest).  On the standard armature
A is the identity and this is exactly mmd_tools' bone-local conversion
``basis = R⁻¹ · M(q) · R``.  Lengths are scaled by 0.08 × (the rig's leg length /
the standard leg length): 0.08 on the standard armature.

The dance is placed in the rig's own body frame: up = legs' midpoint -> head,
left = right -> left (legs and arms), found from the rest joints in world space
and matched to the standard armature's.  So a rig turned in its object, or
stored Y-up inside an object turned 90° (as FBX imports are), dances facing its
own front; on the standard armature the frame is the identity.

Arrays: T frames; J = 26 standard joints; quaternions x, y, z, w.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..core import quat
from ..core.errors import UserInputError
from ..core.skeleton import POSE_BONES, POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD
from .armature import (MMD_TO_METRES, blender_to_mmd_positions, blender_to_mmd_quaternions,
                       mmd_to_blender_positions, mmd_to_blender_quaternions,
                       standard_rest_directions_blender)


class BoneMappingError(UserInputError):
    """An armature whose bones cannot be matched to the standard MMD humanoid."""


#: The roles a dance drives: the standard bones of the 79-d pose.
ROLES = POSE_BONES
#: Roles that must be found on an armature.
REQUIRED_ROLES = ("下半身", "上半身", "頭", "左腕", "左ひじ", "右腕", "右ひじ", "左足", "左ひざ", "右足", "右ひざ")
OPTIONAL_ROLES = tuple(r for r in ROLES if r not in REQUIRED_ROLES)
#: Roles whose rest direction is matched to MMD's (limbs always; torso when close, see _alignment).
LIMB_ROLES = tuple(s + b for s in "左右" for b in ("肩", "腕", "ひじ", "手首", "足", "ひざ", "足首"))
TORSO_ALIGNED_ROLES = ("上半身", "上半身2", "首", "頭")

_SIDES = {"左": "L", "右": "R"}


def _key(name: str) -> str:
    """Name compared without case, spaces, dots, underscores, hyphens or colons."""
    return re.sub(r"[\s._\-:]", "", name).lower()


def _strip_mixamo(name: str) -> str:
    return re.sub(r"^mixamorig\d*[:_]?", "", name, flags=re.IGNORECASE)


def _sided(role: str) -> tuple[str | None, str]:
    """('L'|'R'|None, stem) of a role: '左腕' -> ('L', '腕')."""
    if role[0] in _SIDES:
        return _SIDES[role[0]], role[1:]
    return None, role


# Per family: role stem -> candidate names.  Sided stems get the family's side forms.
_MMD_TOOLS_EN = {
    "センター": ["Center"], "上半身": ["UpperBody", "upper body", "upper_body"],
    "上半身2": ["UpperBody2", "upper body2", "upper body 2", "upper_body2"],
    "首": ["Neck"], "頭": ["Head"], "下半身": ["LowerBody", "lower body", "lower_body"],
    "肩": ["Shoulder"], "腕": ["Arm"], "ひじ": ["Elbow"], "手首": ["Wrist"],
    "足": ["Leg"], "ひざ": ["Knee"], "足首": ["Ankle"],
}
_MIXAMO = {
    "下半身": ["Hips"], "上半身": ["Spine"], "上半身2": ["Spine2", "Spine1"], "首": ["Neck"], "頭": ["Head"],
    "肩": ["Shoulder"], "腕": ["Arm"], "ひじ": ["ForeArm"], "手首": ["Hand"],
    "足": ["UpLeg"], "ひざ": ["Leg"], "足首": ["Foot"],
}
_RIGIFY = {
    "下半身": ["spine"], "上半身": ["spine.001"], "上半身2": ["spine.003", "spine.002"],
    "首": ["spine.004"], "頭": ["spine.006", "spine.005"],
    "肩": ["shoulder"], "腕": ["upper_arm"], "ひじ": ["forearm"], "手首": ["hand"],
    "足": ["thigh"], "ひざ": ["shin"], "足首": ["foot"],
}
_VRM = {
    "下半身": ["hips"], "上半身": ["spine"], "上半身2": ["upperChest", "chest"], "首": ["neck"], "頭": ["head"],
    "肩": ["Shoulder"], "腕": ["UpperArm"], "ひじ": ["LowerArm"], "手首": ["Hand"],
    "足": ["UpperLeg"], "ひざ": ["LowerLeg"], "足首": ["Foot"],
}
_VROID = {
    "下半身": ["Hips"], "上半身": ["Spine"], "上半身2": ["UpperChest", "Chest"], "首": ["Neck"], "頭": ["Head"],
    "肩": ["Shoulder"], "腕": ["UpperArm"], "ひじ": ["LowerArm"], "手首": ["Hand"],
    "足": ["UpperLeg"], "ひざ": ["LowerLeg"], "足首": ["Foot"],
}
_GENERIC = {
    "センター": ["root_center", "center"], "下半身": ["hips", "pelvis", "hip"], "上半身": ["spine", "spine1", "abdomen"],
    "上半身2": ["chest", "upper_chest", "spine2", "spine_02", "spine.002"], "首": ["neck"], "頭": ["head"],
    "肩": ["shoulder", "clavicle", "collar"], "腕": ["upper_arm", "upperarm", "arm"],
    "ひじ": ["forearm", "lower_arm", "lowerarm", "elbow"], "手首": ["hand", "wrist"],
    "足": ["thigh", "upper_leg", "upperleg", "upleg"], "ひざ": ["shin", "calf", "lower_leg", "lowerleg", "knee"],
    "足首": ["foot", "ankle"],
}


def _family_candidates(family: str, role: str) -> list[str]:
    """Candidate bone names (any case/separators) of one role in one naming family."""
    side, stem = _sided(role)
    if family == "mmd":
        if side is None:
            return [role]
        return [role, f"{stem}.{side}", f"{stem}_{side}"]
    table = {"mmd_en": _MMD_TOOLS_EN, "mixamo": _MIXAMO, "rigify": _RIGIFY, "vrm": _VRM, "vroid": _VROID,
             "generic": _GENERIC}[family]
    stems = table.get(stem if side else role, [])
    if side is None:
        if family == "rigify":
            return [f"DEF-{s}" for s in stems]
        if family == "vroid":
            return [f"J_Bip_C_{s}" for s in stems]
        return list(stems)
    word = {"L": "Left", "R": "Right"}[side]
    out = []
    for s in stems:
        if family == "mixamo":
            out.append(f"{word}{s}")
        elif family == "vrm":
            out.append(f"{word.lower()}{s}")
        elif family == "vroid":
            out.append(f"J_Bip_{side}_{s}")
        elif family == "rigify":
            out.append(f"DEF-{s}.{side}")
        elif family == "mmd_en":
            out += [f"{s}.{side}", f"{s}_{side}", f"{word}{s}"]
        else:  # generic: suffix or prefix side markers
            out += [f"{s}.{side}", f"{s}_{side}", f"{side}_{s}", f"{word}{s}", f"{s}{word}", f"{side}{s}"]
    return out


FAMILIES = ("mmd", "mmd_en", "mixamo", "rigify", "vroid", "vrm", "generic")
FAMILY_LABELS = {"mmd": "MMD (Japanese)", "mmd_en": "MMD English / mmd_tools", "mixamo": "Mixamo",
                 "rigify": "Rigify (DEF-)", "vroid": "VRoid", "vrm": "VRM humanoid", "generic": ".L/.R names"}


@dataclass
class BoneMap:
    """Which rig bone plays each standard role.

    Attributes:
        bones: role (Japanese standard name) -> rig bone name, for the roles found.
        family: the naming family that matched most bones.
    """

    bones: dict[str, str]
    family: str = "custom"

    @property
    def missing_required(self) -> list[str]:
        return [r for r in REQUIRED_ROLES if r not in self.bones]

    @property
    def missing_optional(self) -> list[str]:
        return [r for r in OPTIONAL_ROLES if r not in self.bones]

    def check(self, armature_name: str = "the armature") -> None:
        """Raise :class:`BoneMappingError` naming what is missing (nothing found, or required roles)."""
        if not self.bones:
            raise BoneMappingError(
                f"{armature_name}: no bone matches a humanoid (MMD, Mixamo, Rigify DEF-, VRM or .L/.R names); "
                "map the bones in the MachineDancing panel or create the standard armature")
        missing = self.missing_required
        if missing:
            names = ", ".join(f"{r} ({STANDARD.names_en[STANDARD.index(r)]})" for r in missing)
            raise BoneMappingError(
                f"{armature_name}: required bone(s) not found: {names}; "
                "pick them in the MachineDancing panel's bone mapping")


def _match_family(family: str, by_key: dict[str, str], used: set[str]) -> dict[str, str]:
    found: dict[str, str] = {}
    for role in ROLES:
        for cand in _family_candidates(family, role):
            name = by_key.get(_key(cand))
            if name is not None and name not in used and name not in found.values():
                found[role] = name
                break
    return found


def auto_map(bone_names) -> BoneMap:
    """Map standard roles to bones of an armature from their names.

    Args:
        bone_names: the armature's bone names (any order).

    Returns:
        A :class:`BoneMap` (possibly incomplete; call ``.check()``).
    """
    names = list(bone_names)
    by_key: dict[str, str] = {}
    for n in names:  # Mixamo prefixes (mixamorig:, mixamorig1:) are not part of the name
        by_key.setdefault(_key(n), n)
        by_key.setdefault(_key(_strip_mixamo(n)), n)
    results = {f: _match_family(f, by_key, set()) for f in FAMILIES}
    best = max(FAMILIES, key=lambda f: (len(results[f]), -FAMILIES.index(f)))
    mapping = dict(results[best])
    if not mapping:
        return BoneMap({}, "none")
    for f in FAMILIES:  # fill the gaps from the other families
        if f == best:
            continue
        for role, name in _match_family(f, by_key, set(mapping.values())).items():
            mapping.setdefault(role, name)
    ordered = {r: mapping[r] for r in ROLES if r in mapping}
    return BoneMap(ordered, best)


# --------------------------------------------------------------------------- the rig at rest

@dataclass
class RigRest:
    """An armature's rest pose, in armature space.

    Attributes:
        names: (nb,) bone names, parents before children.
        parents: (nb,) parent index, -1 for roots.
        rest_rot: (nb, 4) rest orientation of each bone (``matrix_local``), x,y,z,w.
        rest_head: (nb, 3) rest head (``head_local``).
        rest_dir: (nb, 3) unit rest direction (the bone's Y axis).
        object_rot: (4,) the object's world rotation, x,y,z,w.
        object_scale: the object's (mean) world scale.
    """

    names: list[str]
    parents: np.ndarray
    rest_rot: np.ndarray
    rest_head: np.ndarray
    rest_dir: np.ndarray
    object_rot: np.ndarray = field(default_factory=lambda: quat.identity())
    object_scale: float = 1.0

    def index(self, name: str) -> int:
        return self.names.index(name)

    @classmethod
    def from_object(cls, armature_obj) -> "RigRest":
        import bpy

        if bpy.context.view_layer is not None:  # matrix_world is stale after a change of location etc.
            bpy.context.view_layer.update()
        bones = armature_obj.data.bones
        order: list = []
        seen = set()

        def visit(b):
            if b.name in seen:
                return
            if b.parent is not None:
                visit(b.parent)
            seen.add(b.name)
            order.append(b)

        for b in bones:
            visit(b)
        index = {b.name: i for i, b in enumerate(order)}
        parents = np.array([index[b.parent.name] if b.parent is not None else -1 for b in order], dtype=int)
        mats = np.array([np.array(b.matrix_local) for b in order]).reshape(-1, 4, 4)
        rest_rot = quat.from_matrix(mats[:, :3, :3])
        rest_head = np.array([tuple(b.head_local) for b in order]).reshape(-1, 3)
        rest_dir = mats[:, :3, 1]
        rest_dir = rest_dir / np.maximum(np.linalg.norm(rest_dir, axis=-1, keepdims=True), 1e-12)
        loc, rot, scale = armature_obj.matrix_world.decompose()
        return cls([b.name for b in order], parents, rest_rot, rest_head, rest_dir,
                   np.array([rot.x, rot.y, rot.z, rot.w]), float(np.mean(np.abs(np.array(scale)))))


def _standard_leg_length_mmd() -> float:
    h = STANDARD.rest_heads
    i, k, a = STANDARD.index("左足"), STANDARD.index("左ひざ"), STANDARD.index("左足首")
    return float(np.linalg.norm(h[k] - h[i]) + np.linalg.norm(h[a] - h[k]))


# --------------------------------------------------------------------------- retargeting

@dataclass
class BoneChannels:
    """Local pose values of one rig bone over T frames.

    Attributes:
        rotation: (T, 4) ``rotation_quaternion`` values as x, y, z, w (continuous in sign).
        location: (T, 3) ``location`` values, or None when the bone is not translated.
    """

    rotation: np.ndarray
    location: np.ndarray | None = None


class Retarget:
    """Moves MMD world poses onto one rig (and back), through each bone's rest orientation."""

    def __init__(self, rig: RigRest, bone_map: BoneMap):
        bone_map.check()
        self.rig = rig
        self.map = {r: b for r, b in bone_map.bones.items() if b in rig.names}
        BoneMap(self.map, bone_map.family).check()
        self.role_of = {b: r for r, b in self.map.items()}
        self.translation_role = POSE_POSITION_BONE if POSE_POSITION_BONE in self.map else "下半身"
        self.translation_bone = self.map[self.translation_role]
        # World rotation each mapped role's bone takes (上半身 takes 上半身2's when that is missing)
        self.source_role = {r: r for r in self.map}
        if "上半身2" not in self.map:
            self.source_role["上半身"] = "上半身2"
        # bones whose pose must be computed: mapped ones and their ancestors, parents first
        need = set()
        for b in self.map.values():
            i = rig.index(b)
            while i >= 0 and i not in need:
                need.add(i)
                i = rig.parents[i]
        self.order = sorted(need)  # rig.names is parents-first
        # G: from MMD's frame (converted to Blender axes) to armature space = object⁻¹ · body frame
        self._g = quat.multiply(quat.conjugate(rig.object_rot), self._body_rotation())
        self._g_inv = quat.conjugate(self._g)
        mmd_dirs = standard_rest_directions_blender()
        self.align = {}
        for role, bone in self.map.items():
            i = rig.index(bone)
            target = quat.rotate(self._g, mmd_dirs[STANDARD.index(role)])
            own = rig.rest_dir[i]
            cos = float(np.clip(np.dot(target, own), -1.0, 1.0))
            if role in LIMB_ROLES or (role in TORSO_ALIGNED_ROLES and cos > np.cos(np.radians(60.0))):
                self.align[bone] = quat.rotation_between(own, target)
            else:
                self.align[bone] = quat.identity()
        self.scale = MMD_TO_METRES * self._rig_size_ratio()

    def _body_rotation(self) -> np.ndarray:
        """(4,) world rotation taking the standard figure's facing onto this rig's, from rest joints.

        Up = legs' midpoint -> head, left = right -> left (legs + arms), for the rig (world) and
        for the standard armature; the identity on the standard armature however it is rolled,
        the rig's own facing for a rig turned in its object or resting along other axes.
        """
        from .armature import MMD_TO_METRES as unit

        def frame(points: dict) -> np.ndarray:
            up = points["頭"] - 0.5 * (points["左足"] + points["右足"])
            left = points["左足"] - points["右足"] + points["左腕"] - points["右腕"]
            up = up / np.linalg.norm(up)
            left = left - np.dot(left, up) * up
            left = left / np.linalg.norm(left)
            m = np.stack([left, np.cross(up, left), up], axis=-1)   # columns: images of X, Y, Z
            return quat.from_matrix(m)

        names = ("頭", "左足", "右足", "左腕", "右腕")
        rig = self.rig
        rig_pts = {n: quat.rotate(rig.object_rot, rig.rest_head[rig.index(self.map[n])]) for n in names}
        mmd_pts = {n: mmd_to_blender_positions(STANDARD.rest_heads[STANDARD.index(n)], unit) for n in names}
        return quat.multiply(frame(rig_pts), quat.conjugate(frame(mmd_pts)))

    def _rig_size_ratio(self) -> float:
        """Rig leg length (world) / the standard armature's (0.08 × MMD); 1 on the standard armature."""
        rig = self.rig
        idx = [rig.index(self.map[r]) for r in ("左足", "左ひざ")]
        heads = rig.rest_head
        thigh = np.linalg.norm(heads[idx[1]] - heads[idx[0]])
        if "左足首" in self.map:
            shin = np.linalg.norm(heads[rig.index(self.map["左足首"])] - heads[idx[1]])
        else:
            shin = thigh
        rig_len = float(thigh + shin) * rig.object_scale
        mmd_len = _standard_leg_length_mmd() * MMD_TO_METRES
        return rig_len / mmd_len if rig_len > 1e-9 else 1.0

    @property
    def keyed_bones(self) -> list[str]:
        """Rig bones that receive keys, in the order of the standard roles."""
        return [self.map[r] for r in ROLES if r in self.map]

    def _chain(self, i: int, pose_rot: dict, pose_head: dict, T: int) -> tuple[np.ndarray, np.ndarray]:
        """Orientation (T, 4) and head (T, 3) bone i would have with an identity basis.

        Blender: ``pose_i = pose_parent · rest_parent⁻¹ · rest_i · basis_i``.
        """
        rig = self.rig
        p = rig.parents[i]
        if p < 0:
            return (np.broadcast_to(rig.rest_rot[i], (T, 4)).copy(),
                    np.broadcast_to(rig.rest_head[i], (T, 3)).copy())
        rel = quat.multiply(pose_rot[p], quat.conjugate(rig.rest_rot[p]))
        return (quat.multiply(rel, rig.rest_rot[i]),
                pose_head[p] + quat.rotate(rel, rig.rest_head[i] - rig.rest_head[p]))

    # ---- MMD -> rig
    @staticmethod
    def _standard_levels() -> list[np.ndarray]:
        """The standard bones grouped by depth (roots first): each level's parents are in earlier ones."""
        depth = np.zeros(STANDARD.num_bones, dtype=int)
        for j in range(STANDARD.num_bones):
            p = STANDARD.parents[j]
            depth[j] = 0 if p < 0 else depth[p] + 1
        return [np.flatnonzero(depth == d) for d in range(depth.max() + 1)]

    def _solve_plan(self):
        """Constants of :meth:`solve`, for all mapped bones at once (computed on first use).

        Walking the rig parents first, every needed bone's pose orientation is
        ``q[anchor] ⊗ C`` with ``anchor`` its nearest mapped ancestor-or-self (the bones
        between rest) and C constant.  A mapped bone i's orientation is
        ``q_i = G ⊗ W_src ⊗ G⁻¹ ⊗ align ⊗ rest_i`` and its basis ``D⁻¹ ⊗ q[anchor of parent]⁻¹
        ⊗ q_i`` with ``D = C_parent ⊗ rest_parent⁻¹ ⊗ rest_i`` (rest_i alone for a root).
        """
        if getattr(self, "_plan", None) is not None:
            return self._plan
        rig = self.rig
        ident = quat.identity()
        anchor, const = {}, {}
        mapped, src, post, parent_anchor, d_inv = [], [], [], [], []
        for i in self.order:
            name = rig.names[i]
            p = rig.parents[i]
            if p < 0:
                p_anchor, d = -1, rig.rest_rot[i]
            else:
                p_anchor = anchor[p]
                d = quat.multiply(quat.multiply(const[p], quat.conjugate(rig.rest_rot[p])), rig.rest_rot[i])
            role = self.role_of.get(name)
            if role is None:
                anchor[i], const[i] = p_anchor, d
                continue
            anchor[i], const[i] = len(mapped), ident
            mapped.append(i)
            src.append(STANDARD.index(self.source_role[role]))
            post.append(quat.multiply(quat.multiply(self._g_inv, self.align[name]), rig.rest_rot[i]))
            parent_anchor.append(p_anchor)
            d_inv.append(quat.conjugate(d))
        self._plan = (np.array(mapped, dtype=int), np.array(src, dtype=int), np.array(post).reshape(-1, 4),
                      np.array(parent_anchor, dtype=int), np.array(d_inv).reshape(-1, 4), anchor, const)
        return self._plan

    def solve(self, world_rot_mmd: np.ndarray, heads_mmd: np.ndarray) -> dict[str, BoneChannels]:
        """Local channels of every mapped bone from MMD world rotations and joint heads.

        All mapped bones at once (see :meth:`_solve_plan`); the translation bone's location
        from its chain's heads.

        Args:
            world_rot_mmd: (T, J, 4) world rotations of the standard bones (MMD frame; rest = identity).
            heads_mmd: (T, J, 3) world heads of the standard bones (MMD units).

        Returns:
            rig bone name -> :class:`BoneChannels` (location only on the translation bone).
        """
        rig = self.rig
        T = world_rot_mmd.shape[0]
        mapped, src, post, parent_anchor, d_inv, anchor, const = self._solve_plan()
        world_b = mmd_to_blender_quaternions(world_rot_mmd[:, src])           # (T, n, 4), Blender world
        q = quat.multiply(quat.multiply(self._g, world_b), post)              # pose orientations (T, n, 4)
        q_parent = np.where((parent_anchor >= 0)[None, :, None], q[:, np.maximum(parent_anchor, 0)],
                            quat.identity())
        basis = quat.multiply(d_inv, quat.multiply(quat.conjugate(q_parent), q))
        basis = quat.make_continuous(quat.normalize(basis), axis=0)
        out: dict[str, BoneChannels] = {}
        for k, i in enumerate(mapped):
            name = rig.names[i]
            loc = self._translation(i, q, anchor, const, heads_mmd, T) if name == self.translation_bone else None
            out[name] = BoneChannels(basis[:, k], loc)
        return out

    def _translation(self, i: int, q: np.ndarray, anchor: dict, const: dict, heads_mmd: np.ndarray,
                     T: int) -> np.ndarray:
        """(T, 3) ``location`` of the translation bone i: where the MMD centre puts its head."""
        rig = self.rig
        chain = []
        j = i
        while j >= 0:
            chain.append(j)
            j = rig.parents[j]
        pose_rot, pose_head = {}, {}
        for j in reversed(chain):              # heads down the chain (the bones' own rotations from q)
            c_rot, c_trans = self._chain(j, pose_rot, pose_head, T)
            a = anchor[j]
            pose_rot[j] = np.broadcast_to(const[j], (T, 4)) if a < 0 else quat.multiply(q[:, a], const[j])
            pose_head[j] = c_trans
        j = STANDARD.index(self.translation_role)
        d_mmd = heads_mmd[:, j] - STANDARD.rest_heads[j]
        d_arm = quat.rotate(self._g, mmd_to_blender_positions(d_mmd, self.scale)) / rig.object_scale
        head = rig.rest_head[i] + d_arm
        return quat.rotate(quat.conjugate(c_rot), head - c_trans)

    def solve_pose(self, pose: np.ndarray) -> dict[str, BoneChannels]:
        """Local channels from 79-d poses ``(T, 79)`` (see :meth:`solve`).

        The standard skeleton's world rotations are composed a hierarchy level at a time;
        only the translation role's head is walked (the one head :meth:`solve` reads).
        """
        pose = np.asarray(pose, dtype=float)
        T = pose.shape[0]
        J = STANDARD.num_bones
        local = quat.identity((T, J))
        rotated = [STANDARD.index(n) for n in POSE_ROTATION_BONES]
        local[:, rotated] = quat.normalize(pose[:, 3:].reshape(T, len(POSE_ROTATION_BONES), 4))
        world = np.empty((T, J, 4))
        for level in self._standard_levels():
            parents = STANDARD.parents[level]
            roots = parents < 0
            world[:, level[roots]] = local[:, level[roots]]
            inner = level[~roots]
            if inner.shape[0]:
                world[:, inner] = quat.multiply(world[:, STANDARD.parents[inner]], local[:, inner])
        heads = np.zeros((T, J, 3))
        j = STANDARD.index(self.translation_role)
        chain = []
        while j >= 0:
            chain.append(j)
            j = STANDARD.parents[j]
        offsets = STANDARD.offsets()
        centre = STANDARD.index(POSE_POSITION_BONE)
        head = None
        for j in reversed(chain):          # MMD's rule: p_j = p_parent + R_parent (offset_j + t_j)
            off = offsets[j] + (pose[:, :3] if j == centre else 0.0)
            p = STANDARD.parents[j]
            head = np.broadcast_to(off, (T, 3)).copy() if p < 0 else head + quat.rotate(world[:, p], off)
            heads[:, j] = head
        return self.solve(world, heads)

    # ---- rig -> MMD
    def pose_from_channels(self, rotations: dict[str, np.ndarray], locations: dict[str, np.ndarray],
                           T: int) -> np.ndarray:
        """79-d poses of the rig's own animation (the inverse of :meth:`solve`).

        Args:
            rotations: bone name -> (T, 4) ``rotation_quaternion`` x,y,z,w (bones absent: rest).
            locations: bone name -> (T, 3) ``location`` (bones absent: zero).
            T: number of frames.

        Returns:
            (T, 79) poses: centre offset (MMD units) + 19 local quaternions.
        """
        rig = self.rig
        pose_rot = {}
        pose_head = {}
        world_mmd = {}
        centre_offset = np.zeros((T, 3))
        for i in self.order:
            name = rig.names[i]
            c_rot, c_trans = self._chain(i, pose_rot, pose_head, T)
            r_i = rig.rest_rot[i]
            basis = rotations.get(name)
            basis = quat.identity((T,)) if basis is None else quat.normalize(basis)
            loc = locations.get(name)
            q = quat.multiply(c_rot, basis)
            head = c_trans if loc is None else c_trans + quat.rotate(c_rot, loc)
            pose_rot[i], pose_head[i] = q, head
            role = self.role_of.get(name)
            if role is None:
                continue
            delta_arm = quat.multiply(q, quat.conjugate(quat.multiply(self.align[name], r_i)))
            delta_mmd_axes = quat.multiply(quat.multiply(self._g_inv, delta_arm), self._g)
            world_mmd[self.source_role[role]] = blender_to_mmd_quaternions(delta_mmd_axes)
            if name == self.translation_bone:
                d_arm = (head - rig.rest_head[i]) * rig.object_scale
                centre_offset = blender_to_mmd_positions(quat.rotate(self._g_inv, d_arm), self.scale)
        # world rotations of all standard roles: missing ones hang from their parent unchanged
        world = {}
        for j, name in enumerate(STANDARD.names):
            if name == POSE_POSITION_BONE:
                world[name] = quat.identity((T,))  # the centre's rotation lives in its children
            elif name in world_mmd:
                world[name] = world_mmd[name]
            else:
                p = STANDARD.parents[j]
                world[name] = world[STANDARD.names[p]] if p >= 0 else quat.identity((T,))
        if "上半身2" not in self.map and "上半身2" in world_mmd:
            world["上半身"] = world_mmd["上半身2"]
            world["上半身2"] = world_mmd["上半身2"]
        pose = np.zeros((T, 3 + 4 * len(POSE_ROTATION_BONES)))
        pose[:, :3] = centre_offset
        for k, name in enumerate(POSE_ROTATION_BONES):
            p = STANDARD.parents[STANDARD.index(name)]
            parent_world = world[STANDARD.names[p]] if p >= 0 else quat.identity((T,))
            local = quat.normalize(quat.multiply(quat.conjugate(parent_world), world[name]))
            pose[:, 3 + 4 * k:7 + 4 * k] = quat.make_continuous(local, axis=0)
        return pose


def pose_to_world(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MMD world rotations (T, J, 4) and heads (T, J, 3) of 79-d poses (T, 79)."""
    rot, trans = STANDARD.pose_to_local(pose)
    heads, world = STANDARD.forward_kinematics(rot, trans)
    return world, heads
