# SPDX-License-Identifier: GPL-3.0-or-later
"""The standard MMD armature and its mannequin."""
import numpy as np

import bpy

from machinedancing.blender.armature import (IK_BONES, mmd_to_blender_positions, mmd_to_blender_quaternions)
from machinedancing.core.motion import quat
from machinedancing.core.motion.skeleton import STANDARD


def test_create_armature_operator_builds_the_standard_rig(scene):
    assert bpy.ops.machinedancing.create_armature() == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "ARMATURE" and scene.machinedancing.target == obj
    bones = obj.data.bones
    assert sorted(b.name for b in bones) == sorted(STANDARD.names)   # Japanese MMD names
    for j, name in enumerate(STANDARD.names):
        b = bones[name]
        np.testing.assert_allclose(b.head_local, mmd_to_blender_positions(STANDARD.rest_heads[j]), atol=1e-6)
        p = STANDARD.parents[j]
        assert (b.parent.name if b.parent else None) == (STANDARD.names[p] if p >= 0 else None)
        assert obj.pose.bones[name].rotation_mode == "QUATERNION"
    # the figure faces -Y with its left (左) side at +X, head up
    assert bones["左腕"].head_local.x > 0 > bones["右腕"].head_local.x
    assert bones["頭"].head_local.z > 1.3
    assert bones["左つま先"].head_local.y < bones["左足首"].head_local.y
    ik = obj.data.collections[[c.name for c in obj.data.collections][0]]
    assert sorted(b.name for b in ik.bones) == sorted(IK_BONES) and ik.is_visible
    # MMD's leg IK as mmd_tools sets up a PMX model's: knee (chain 2) -> 足ＩＫ, ankle (chain 1) -> つま先ＩＫ
    for side in "左右":
        (knee,) = obj.pose.bones[side + "ひざ"].constraints
        (ankle,) = obj.pose.bones[side + "足首"].constraints
        assert (knee.type, knee.target, knee.subtarget, knee.chain_count) == ("IK", obj, side + "足ＩＫ", 2)
        assert (ankle.type, ankle.target, ankle.subtarget, ankle.chain_count) == ("IK", obj, side + "つま先ＩＫ", 1)
        assert knee.influence == ankle.influence == 1.0 and not (knee.mute or ankle.mute)


def test_mannequin_is_bound_to_the_bones(scene):
    bpy.ops.machinedancing.create_armature()
    obj = bpy.context.active_object
    (mesh,) = [c for c in obj.children if c.type == "MESH"]
    mods = [m for m in mesh.modifiers if m.type == "ARMATURE"]
    assert len(mods) == 1 and mods[0].object == obj
    groups = {g.index: g.name for g in mesh.vertex_groups}
    assert set(groups.values()) <= set(obj.data.bones.keys()) and "頭" in groups.values()
    # every vertex belongs to exactly one bone with weight 1
    for v in mesh.data.vertices:
        assert len(v.groups) == 1 and v.groups[0].weight == 1.0
    # rotating the left elbow moves the left forearm capsule and nothing on the right
    deps = bpy.context.evaluated_depsgraph_get()
    rest = np.array([tuple(v.co) for v in mesh.evaluated_get(deps).data.vertices])
    obj.pose.bones["左ひじ"].rotation_quaternion = (0.7071, 0.7071, 0.0, 0.0)
    deps = bpy.context.evaluated_depsgraph_get()
    deps.update()
    posed = np.array([tuple(v.co) for v in mesh.evaluated_get(deps).data.vertices])
    moved = np.linalg.norm(posed - rest, axis=1) > 1e-4
    elbow_group = [i for i, n in groups.items() if n == "左ひじ"][0]
    in_elbow = np.array([v.groups[0].group == elbow_group for v in mesh.data.vertices])
    assert moved[in_elbow].all() and moved.sum() >= in_elbow.sum()
    right = np.array([groups[v.groups[0].group].startswith("右") for v in mesh.data.vertices])
    assert not moved[right].any()


def test_coordinate_conversion_is_a_consistent_reflection():
    rng = np.random.default_rng(0)
    q = quat.normalize(rng.normal(size=(50, 4)))
    v = rng.normal(size=(50, 3))
    # rotating then converting == converting then rotating with the converted quaternion
    lhs = mmd_to_blender_positions(quat.rotate(q, v), 1.0)
    rhs = quat.rotate(mmd_to_blender_quaternions(q), mmd_to_blender_positions(v, 1.0))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    np.testing.assert_allclose(mmd_to_blender_quaternions(mmd_to_blender_quaternions(q)), q)


def test_package_imports_as_plain_machinedancing_and_registers(addon):
    """The ``addon`` fixture imports plain ``machinedancing`` (addon/ on sys.path) and calls register()."""
    import machinedancing

    assert addon is machinedancing and machinedancing.__name__ == "machinedancing"
    assert hasattr(machinedancing, "register") and hasattr(machinedancing, "unregister")
    assert "MachineDancing" in bpy.types.VIEW3D_PT_machinedancing.bl_category
    for op in ("create_armature", "import_vmd", "export_vmd", "detect_beats", "generate_dance", "train_model"):
        getattr(bpy.ops.machinedancing, op).get_rna_type()


def test_manifest_is_a_valid_extension_manifest():
    import tomllib
    from pathlib import Path

    import machinedancing

    manifest = tomllib.loads((Path(machinedancing.__file__).parent / "blender_manifest.toml").read_text())
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "machinedancing" and manifest["type"] == "add-on"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["blender_version_min"] == "4.2.0"
    assert set(manifest["permissions"]) == {"files"}
    for reason in manifest["permissions"].values():
        assert 0 < len(reason) <= 64 and not reason.endswith(".")
    assert len(manifest["tagline"]) <= 64 and not manifest["tagline"].endswith(".")
