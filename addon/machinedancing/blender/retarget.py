# SPDX-License-Identifier: GPL-3.0-or-later
"""Any humanoid armature: find its bones, and move MMD poses onto it through each bone's rest.

Bone names (:func:`auto_map`, from :mod:`..core.motion.bone_map`, shared with the BVH
converter): the Japanese MMD names, mmd_tools' / PMX English names, Mixamo,
Rigify deform bones, VRM / VRoid, Rokoko, Poser / Second Life, Blender's
meta-rig and common ``.L``/``.R`` names.  The family matching the most bones
wins and the others fill its gaps.  Required roles (hips, spine, head, arms,
elbows, legs, knees) must be found; 上半身2 (chest), centre, neck, shoulders,
wrists and ankles are optional: a missing 上半身2 is folded into 上半身, a
missing centre puts the translation on the hips bone.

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

The rest alignment, the body frame and the world rotations -> 79-d pose step are
the core's (:mod:`..core.motion.retarget`), which the BVH converter shares.

The dance is placed in the rig's own body frame: up = legs' midpoint -> head,
left = right -> left (legs and arms), found from the rest joints in world space
and matched to the standard armature's.  So a rig turned in its object, or
stored Y-up inside an object turned 90° (as FBX imports are), dances facing its
own front; on the standard armature the frame is the identity.

Arrays: T frames; J = 26 standard joints; quaternions x, y, z, w.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.motion import quat
from ..core.motion.bone_map import (FAMILIES, FAMILY_LABELS, OPTIONAL_ROLES, REQUIRED_ROLES, ROLES, BoneMap,
                             BoneMappingError, auto_map)
from ..core.motion.retarget import (BODY_FRAME_ROLES, body_rotation, pose_from_world_rotations, pose_to_world,
                             rest_alignments, standard_leg_length)
from ..core.motion.skeleton import POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD
from .armature import (MMD_TO_METRES, blender_to_mmd_positions, blender_to_mmd_quaternions,
                       mmd_to_blender_positions, mmd_to_blender_quaternions,
                       standard_rest_directions_blender)

__all__ = ["FAMILIES", "FAMILY_LABELS", "OPTIONAL_ROLES", "REQUIRED_ROLES", "ROLES", "BoneMap",
           "BoneMappingError", "auto_map", "RigRest", "BoneChannels", "Retarget", "pose_to_world"]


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
        roles = list(self.map)
        targets = quat.rotate(self._g, mmd_dirs[[STANDARD.index(r) for r in roles]])
        own = rig.rest_dir[[rig.index(self.map[r]) for r in roles]]
        self.align = dict(zip((self.map[r] for r in roles), rest_alignments(roles, own, targets)))
        self.scale = MMD_TO_METRES * self._rig_size_ratio()

    def _body_rotation(self) -> np.ndarray:
        """(4,) world rotation taking the standard figure's facing onto this rig's, from rest joints.

        Up = legs' midpoint -> head, left = right -> left (legs + arms), for the rig (world) and
        for the standard armature; the identity on the standard armature however it is rolled,
        the rig's own facing for a rig turned in its object or resting along other axes.
        """
        rig = self.rig
        rig_pts = {n: quat.rotate(rig.object_rot, rig.rest_head[rig.index(self.map[n])]) for n in BODY_FRAME_ROLES}
        mmd_pts = {n: mmd_to_blender_positions(STANDARD.rest_heads[STANDARD.index(n)], MMD_TO_METRES)
                   for n in BODY_FRAME_ROLES}
        return body_rotation(rig_pts, mmd_pts)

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
        mmd_len = standard_leg_length() * MMD_TO_METRES
        return rig_len / mmd_len if rig_len > 1e-9 else 1.0

    def armature_offsets(self, d_mmd: np.ndarray) -> np.ndarray:
        """Moves ``(..., 3)`` in MMD's world (MMD units) as moves in the rig's armature space: the
        rig's body frame, axes and size (a bone's head moves by this from its rest head)."""
        return quat.rotate(self._g, mmd_to_blender_positions(d_mmd, self.scale)) / self.rig.object_scale

    def mmd_offsets(self, d_arm: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`armature_offsets`: armature-space moves ``(..., 3)`` in MMD units."""
        return blender_to_mmd_positions(quat.rotate(self._g_inv, d_arm * self.rig.object_scale), self.scale)

    def armature_rotations(self, q_mmd: np.ndarray) -> np.ndarray:
        """World rotations ``(..., 4)`` in MMD's frame as rotations in the rig's armature space."""
        return quat.multiply(quat.multiply(self._g, mmd_to_blender_quaternions(q_mmd)), self._g_inv)

    def mmd_rotations(self, d_arm: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`armature_rotations`."""
        return blender_to_mmd_quaternions(quat.multiply(quat.multiply(self._g_inv, d_arm), self._g))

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
    def _solve_plan(self):
        """Constants of :meth:`solve_pose`, for all mapped bones at once (computed on first use).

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

    def _translation(self, i: int, q_of, anchor: dict, const: dict, head_mmd: np.ndarray,
                     T: int) -> np.ndarray:
        """(T, 3) ``location`` of the translation bone i: where the MMD centre puts its head
        (``q_of(k)``: the pose orientation (T, 4) of mapped bone k; ``head_mmd (T, 3)``: the
        translation role's head in MMD's world)."""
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
            pose_rot[j] = np.broadcast_to(const[j], (T, 4)) if a < 0 else quat.multiply(q_of(a), const[j])
            pose_head[j] = c_trans
        j = STANDARD.index(self.translation_role)
        head = rig.rest_head[i] + self.armature_offsets(head_mmd - STANDARD.rest_heads[j])
        return quat.rotate(quat.conjugate(c_rot), head - c_trans)

    def _pose_plan(self):
        """Constants of :meth:`solve_pose` (computed on first use).

        With ``q_k = G ⊗ B(W_k) ⊗ post_k`` (:meth:`_solve_plan`; B the axis change, a
        homomorphism) a mapped bone's basis ``D⁻¹ ⊗ q_pa⁻¹ ⊗ q_k`` is
        ``left_k ⊗ B(W_a⁻¹ ⊗ W_k) ⊗ post_k`` with ``left_k = D⁻¹ ⊗ post_pa⁻¹`` and ``a`` the
        source role of its parent anchor ``pa`` (``left_k = D⁻¹ ⊗ G`` and ``W_k`` alone for a
        root): only the standard rotation of a role relative to another is needed, which is the
        product of the pose's local rotations between them.

        The map ``r -> left_k ⊗ B(r) ⊗ post_k`` is linear in r's components: ``linear[k]``
        (4, 4) is its matrix (column j: the image of the j-th unit quaternion).

        Returns ``(linear (n, 4, 4), relative_to (n,) standard index or -1)``.
        """
        if getattr(self, "_fused", None) is not None:
            return self._fused
        mapped, src, post, parent_anchor, d_inv, _, _ = self._solve_plan()
        root = parent_anchor < 0
        pa = np.maximum(parent_anchor, 0)
        left = quat.multiply(d_inv, np.where(root[:, None], self._g, quat.conjugate(post[pa])))      # (n, 4)
        units = mmd_to_blender_quaternions(np.eye(4))                                                 # (4, 4)
        linear = quat.multiply(quat.multiply(left[:, None], units[None]), post[:, None]).transpose(0, 2, 1)
        relative_to = np.where(root, -1, src[pa])
        self._fused = (linear, relative_to)
        return self._fused

    def solve_pose(self, pose: np.ndarray) -> dict[str, BoneChannels]:
        """Local channels ``rig bone -> BoneChannels`` from 79-d poses ``(T, 79)`` (location only
        on the translation bone): each mapped bone's basis from the pose's local rotations between
        its role and its parent's, two constant products (see :meth:`_pose_plan`); world
        rotations only along the translation role's chain."""
        pose = np.asarray(pose, dtype=float)
        T = pose.shape[0]
        local = _StandardRotations(pose)
        mapped, src, post, _, _, anchor, const = self._solve_plan()
        linear, relative_to = self._pose_plan()
        rel = np.empty((4, mapped.shape[0], T))                 # component-major
        for k in range(mapped.shape[0]):
            rel[:, k] = local.relative(relative_to[k], int(src[k]))
        maps = linear.transpose(2, 1, 0)[:, :, :, None]          # (4 in, 4 out, n, 1)
        basis = maps[0] * rel[0]
        term = np.empty_like(basis)                              # (in place: fresh memory costs page faults)
        for j in range(1, 4):
            basis += np.multiply(maps[j], rel[j], out=term)
        del term
        basis = quat.normalize_cm(basis, in_place=True)
        d = np.einsum("cnt,cnt->nt", basis[:, :, 1:], basis[:, :, :-1])    # signs continuous in time
        flips = np.cumsum(d < 0.0, axis=-1)
        basis[:, :, 1:] *= np.where(flips % 2 == 1, -1.0, 1.0)
        basis = np.ascontiguousarray(basis.transpose(1, 2, 0))   # (n, T, 4)

        def q_of(k):                     # pose orientation (T, 4) of mapped bone k
            world_b = mmd_to_blender_quaternions(local.relative(-1, int(src[k])).T)
            return quat.multiply(quat.multiply(self._g, world_b), post[k])

        out: dict[str, BoneChannels] = {}
        for k, i in enumerate(mapped):
            name = self.rig.names[i]
            loc = None
            if name == self.translation_bone:
                loc = self._translation(int(i), q_of, anchor, const, self._translation_head(pose, local), T)
            out[name] = BoneChannels(basis[k], loc)
        return out

    def _translation_head(self, pose: np.ndarray, local: "_StandardRotations") -> np.ndarray:
        """(T, 3) head of the translation role in MMD's world (MMD's rule
        ``p_j = p_parent + R_parent (offset_j + t_j)`` down its chain)."""
        T = pose.shape[0]
        j = STANDARD.index(self.translation_role)
        chain = []
        while j >= 0:
            chain.append(j)
            j = STANDARD.parents[j]
        offsets = STANDARD.offsets()
        centre = STANDARD.index(POSE_POSITION_BONE)
        head = None
        for j in reversed(chain):
            off = offsets[j] + (pose[:, :3] if j == centre else 0.0)
            p = STANDARD.parents[j]
            head = (np.broadcast_to(off, (T, 3)).copy() if p < 0
                    else head + quat.rotate(local.relative(-1, int(p)).T, off))
        return head

    # ---- rig -> MMD
    def pose_from_channels(self, rotations: dict[str, np.ndarray], locations: dict[str, np.ndarray],
                           T: int) -> np.ndarray:
        """79-d poses of the rig's own animation (the inverse of :meth:`solve_pose`).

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
            world_mmd[self.source_role[role]] = self.mmd_rotations(delta_arm)
            if name == self.translation_bone:
                centre_offset = self.mmd_offsets(head - rig.rest_head[i])
        if "上半身2" not in self.map and "上半身2" in world_mmd:   # the rig's one spine bone drives both
            world_mmd["上半身"] = world_mmd["上半身2"]
        # missing roles hang from their parent unchanged
        return pose_from_world_rotations(world_mmd, centre_offset)



class _StandardRotations:
    """The standard skeleton's rotations of a pose sequence, relative to one another, component-major.

    ``relative(a, b)``: ``W_a⁻¹ ⊗ W_b`` (4, T) for standard bones a, b (``a = -1``: the world
    rotation ``W_b``), the product of the pose's local rotations from below ``a`` down to ``b``
    when ``a`` is an ancestor of ``b`` (bones the pose does not rotate are skipped: identity);
    otherwise from the two world rotations.  World rotations are kept once computed.
    """

    def __init__(self, pose: np.ndarray):
        T = pose.shape[0]
        rotations = quat.normalize_cm(np.ascontiguousarray(
            pose[:, 3:].reshape(T, len(POSE_ROTATION_BONES), 4).transpose(2, 1, 0)))      # (4, 19, T)
        self.local = {STANDARD.index(n): rotations[:, k] for k, n in enumerate(POSE_ROTATION_BONES)}
        self.T = T
        self._world: dict = {}

    def relative(self, a: int, b: int) -> np.ndarray:
        path = []
        j = b
        while j >= 0 and j != a:
            path.append(j)
            j = int(STANDARD.parents[j])
        if j != a:                                   # a is not an ancestor of b
            return quat.multiply_cm(quat.conjugate_cm(self.relative(-1, a)), self.relative(-1, b))
        if a < 0 and b in self._world:
            return self._world[b]
        out = None
        for j in reversed(path):
            q = self.local.get(j)
            if q is not None:
                out = q if out is None else quat.multiply_cm(out, q)
        out = np.ascontiguousarray(quat.identity((self.T,)).T) if out is None else out
        if a < 0:
            self._world[b] = out
        return out
