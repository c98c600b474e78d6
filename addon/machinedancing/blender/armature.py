# SPDX-License-Identifier: GPL-3.0-or-later
"""The standard MMD armature (Japanese bone names, from ``core.motion.skeleton.STANDARD``) and its mannequin.

Coordinates: core works in MMD's own frame (left-handed, +Y up, facing -Z, MMD
units).  Blender gets positions ``(x, y, z)_MMD -> (x, z, y) * 0.08`` (metres;
the figure faces -Y, its left side is +X) and rotations through the same
reflection: a quaternion ``(x, y, z, w)`` becomes ``(-x, -z, -y, w)``.

The armature has one bone per joint of ``STANDARD`` (26, IK bones included,
in their own bone collection), each pointing at its main child, roll 0,
nothing connected (so every bone may be translated).  MMD's leg IK is set up as
mmd_tools sets up a PMX model's: an IK constraint on each knee (ひざ, chain 2)
reaching 足ＩＫ and on each ankle (足首, chain 1) reaching つま先ＩＫ
(:data:`LEG_IK_CONSTRAINTS`).  An action keyed as FK keys their influence 0; a
dance keyed through IK keys the IK bones and the influence 1 (:mod:`.leg_ik`).  The mannequin is one
mesh of capsules, one per bone, each bound to its bone by a vertex group with
weight 1 and an Armature modifier: enough for Workbench previews.
"""
from __future__ import annotations

import numpy as np

import bpy

from ..core.motion.retarget import STANDARD_TAILS as STANDARD_TAILS_MMD   # (J, 3) rest tails, MMD units
from ..core.motion.retarget import standard_rest_directions
from ..core.motion.skeleton import STANDARD

#: Metres per MMD unit (what mmd_tools uses).
MMD_TO_METRES = 0.08
#: Name given to a new standard armature (Blender adds .001 etc. when taken).
STANDARD_ARMATURE_NAME = "MMD Standard"
#: Bone collection holding the IK bones.
IK_COLLECTION_NAME = "Leg IK"
#: Name of the mannequin's material.
MANNEQUIN_MATERIAL_NAME = "MachineDancing Mannequin"

IK_BONES = ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")
#: The leg IK constraints: (bone carrying it, target bone, chain length, iterations: MMD's loop
#: counts).  No limits on the knee: Blender's solver, starting from legs MMD's IK solved, keeps them
#: (a knee locked to one axis is not MMD's hinge, whose axis is the world's x, not the tilted bone's:
#: locked, Blender's knees went 0.04 u off MMD's at the median on WAVEFILE).
LEG_IK_CONSTRAINTS = tuple((chain.chain[0], chain.ik_bone, len(chain.chain), chain.iterations)
                           for chain in STANDARD.ik_chains)


# --------------------------------------------------------------------------- coordinates

def mmd_to_blender_positions(p: np.ndarray, scale: float = MMD_TO_METRES) -> np.ndarray:
    """MMD positions ``(..., 3)`` -> Blender ``(..., 3)``: ``(x, z, y) * scale``."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], p[..., 2], p[..., 1]], axis=-1) * scale


def blender_to_mmd_positions(p: np.ndarray, scale: float = MMD_TO_METRES) -> np.ndarray:
    """Inverse of :func:`mmd_to_blender_positions`, ``(..., 3)``."""
    p = np.asarray(p, dtype=float)
    return np.stack([p[..., 0], p[..., 2], p[..., 1]], axis=-1) / scale


def mmd_to_blender_quaternions(q: np.ndarray) -> np.ndarray:
    """MMD rotations ``(..., 4)`` x,y,z,w -> the same rotation in Blender's frame, x,y,z,w.

    The axis swap y<->z is a reflection, so the rotation axis (a pseudo-vector)
    flips: ``(x, y, z, w) -> (-x, -z, -y, w)``.  The map is its own inverse.
    """
    q = np.asarray(q, dtype=float)
    return np.stack([-q[..., 0], -q[..., 2], -q[..., 1], q[..., 3]], axis=-1)


blender_to_mmd_quaternions = mmd_to_blender_quaternions


# --------------------------------------------------------------------------- the standard rig

def standard_rest_directions_blender() -> np.ndarray:
    """(J, 3) unit head->tail direction of each standard bone at rest, in Blender's frame."""
    return mmd_to_blender_positions(standard_rest_directions(), 1.0)


def _ensure_object_mode(context) -> None:
    if context.mode != "OBJECT" and bpy.ops.object.mode_set.poll():
        bpy.ops.object.mode_set(mode="OBJECT")


def create_standard_armature(context=None, *, name: str = STANDARD_ARMATURE_NAME, collection=None,
                             with_mannequin: bool = True, location=(0.0, 0.0, 0.0),
                             scale: float = MMD_TO_METRES):
    """Create the standard MMD armature (and its mannequin) and make it the active object.

    Args:
        context: a Blender context (``bpy.context`` when None).
        name: object and armature data name.
        collection: where to link the objects (the scene's active collection when None).
        with_mannequin: also create the capsule mannequin bound to the bones.
        location: object location (metres).
        scale: metres per MMD unit (0.08 as mmd_tools).

    Returns:
        The armature object, in Object mode, selected and active.
    """
    context = context or bpy.context
    _ensure_object_mode(context)
    collection = collection or context.collection or context.scene.collection
    data = bpy.data.armatures.new(name)
    data.display_type = "STICK"
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    obj.show_in_front = True
    collection.objects.link(obj)
    view_layer = context.view_layer
    for other in list(context.selected_objects):
        other.select_set(False)
    view_layer.objects.active = obj
    obj.select_set(True)

    heads = mmd_to_blender_positions(STANDARD.rest_heads, scale)
    tails = mmd_to_blender_positions(STANDARD_TAILS_MMD, scale)
    with context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                               selected_editable_objects=[obj]):
        bpy.ops.object.mode_set(mode="EDIT")
        try:
            edit_bones = data.edit_bones
            made = []
            for j, bone_name in enumerate(STANDARD.names):
                eb = edit_bones.new(bone_name)
                eb.head = heads[j]
                eb.tail = tails[j]
                eb.roll = 0.0
                eb.use_connect = False
                made.append(eb)
            for j, p in enumerate(STANDARD.parents):
                if p >= 0:
                    made[j].parent = made[p]
        finally:
            bpy.ops.object.mode_set(mode="OBJECT")
    ik = data.collections.new(IK_COLLECTION_NAME)
    for bone_name in IK_BONES:
        ik.assign(data.bones[bone_name])
    for pb in obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    for bone_name, target, chain, iterations in LEG_IK_CONSTRAINTS:
        c = obj.pose.bones[bone_name].constraints.new("IK")
        c.target, c.subtarget, c.chain_count, c.iterations = obj, target, chain, iterations
    if with_mannequin:
        create_mannequin(obj, collection=collection)
    for other in list(context.selected_objects):
        other.select_set(other == obj)
    view_layer.objects.active = obj
    return obj


# --------------------------------------------------------------------------- mannequin

#: Capsule radius per bone, MMD units (bones absent here get no capsule).
_MANNEQUIN_RADII = {
    "上半身": 1.25, "上半身2": 1.35, "首": 0.42, "頭": 1.2, "下半身": 1.3,
    "左肩": 0.42, "左腕": 0.45, "左ひじ": 0.38, "左手首": 0.32,
    "右肩": 0.42, "右腕": 0.45, "右ひじ": 0.38, "右手首": 0.32,
    "左足": 0.72, "左ひざ": 0.55, "左足首": 0.38,
    "右足": 0.72, "右ひざ": 0.55, "右足首": 0.38,
}


def capsule(p0: np.ndarray, p1: np.ndarray, radius: float, *, around: int = 12, cap_rings: int = 4
            ) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """A closed capsule mesh around the segment p0 -> p1.

    Returns:
        vertices (V, 3) and faces (index tuples, triangles at the poles, quads elsewhere).
    """
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    a = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    ang = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    circle = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v  # (around, 3)
    rings = []
    # hemisphere at p0 (from just after the pole to the equator), then at p1
    for k in range(1, cap_rings + 1):
        phi = -0.5 * np.pi + 0.5 * np.pi * k / cap_rings
        rings.append(p0 + radius * (np.cos(phi) * circle + np.sin(phi) * a))
    for k in range(0, cap_rings):
        phi = 0.5 * np.pi * k / cap_rings
        rings.append(p1 + radius * (np.cos(phi) * circle + np.sin(phi) * a))
    verts = [p0 - radius * a] + [pt for ring in rings for pt in ring] + [p1 + radius * a]
    verts = np.array(verts)
    n_rings = len(rings)
    faces: list[tuple[int, ...]] = []
    top = len(verts) - 1
    for i in range(around):
        j = (i + 1) % around
        faces.append((0, 1 + j, 1 + i))
    for r in range(n_rings - 1):
        base0 = 1 + r * around
        base1 = base0 + around
        for i in range(around):
            j = (i + 1) % around
            faces.append((base0 + i, base0 + j, base1 + j, base1 + i))
    last = 1 + (n_rings - 1) * around
    for i in range(around):
        j = (i + 1) % around
        faces.append((last + i, last + j, top))
    return verts, faces


def _mannequin_material():
    mat = bpy.data.materials.get(MANNEQUIN_MATERIAL_NAME)
    if mat is None:
        mat = bpy.data.materials.new(MANNEQUIN_MATERIAL_NAME)
        mat.diffuse_color = (0.82, 0.84, 0.9, 1.0)
    return mat


def create_mannequin(armature_obj, *, collection=None, name: str | None = None):
    """A capsule mannequin bound to a standard armature's bones (vertex groups + Armature modifier).

    Capsules follow each bone's rest head -> tail (in the armature's space);
    bones not in the radius table (centre, toes, IK) get none.

    Returns:
        The mesh object, parented to ``armature_obj``.
    """
    collection = collection or (armature_obj.users_collection[0] if armature_obj.users_collection
                                else bpy.context.scene.collection)
    name = name or f"{armature_obj.name} Mannequin"
    all_verts = []
    all_faces = []
    groups: list[tuple[str, int, int]] = []
    offset = 0
    unit = MMD_TO_METRES
    bones = armature_obj.data.bones
    for bone_name, radius in _MANNEQUIN_RADII.items():
        bone = bones.get(bone_name)
        if bone is None:
            continue
        head = np.array(bone.head_local)
        tail = np.array(bone.tail_local)
        r = radius * unit
        if bone_name == "頭":  # a round head above the neck
            centre = head + 0.5 * (tail - head)
            head, tail = centre - 0.15 * (tail - head), centre + 0.15 * (tail - head)
        else:  # shorten so neighbouring capsules meet at the joints, not overlap wildly
            d = tail - head
            length = float(np.linalg.norm(d))
            inset = min(0.5 * r, 0.25 * length)
            if length > 1e-9:
                head = head + d / length * inset
                tail = tail - d / length * inset
        verts, faces = capsule(head, tail, r)
        all_verts.append(verts)
        all_faces.extend(tuple(i + offset for i in f) for f in faces)
        groups.append((bone_name, offset, offset + len(verts)))
        offset += len(verts)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.concatenate(all_verts).tolist(), [], all_faces)
    mesh.update()
    mesh.shade_smooth()
    mesh.materials.append(_mannequin_material())
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    obj.parent = armature_obj
    for bone_name, start, stop in groups:
        vg = obj.vertex_groups.new(name=bone_name)
        vg.add(list(range(start, stop)), 1.0, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = armature_obj
    return obj
