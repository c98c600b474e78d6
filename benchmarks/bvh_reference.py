# SPDX-License-Identifier: GPL-3.0-or-later
"""Our BVH conversion against Blender's own BVH importer (``bpy.ops.import_anim.bvh``).

For one take: Blender imports the BVH onto an armature of its own (the reference);
we convert it to a VMD (``convert``'s path), read the VMD back and bake it (IK off,
so FK).  At every VMD frame f (Blender frame 1 + f / 30 / frame_time) the limbs'
directions are expressed in each body's own frame (origin between the hip joints,
up towards the neck, right = left hip -> right hip) and compared:

- angle between the two directions per limb (upper arm, forearm, thigh, shin, each
  side; head = neck -> head): median and 95th percentile;
- left / right: the angle between the two bodies' right axes in the world (our
  figure turned by the axis conversion; a mirrored or swapped figure points the
  other way), and each side's upper arm compared with the other side's;
- the feet: per second, our lowest ankle height against the capture's (scaled onto
  the rest ankle height), and against the rest ankle height in the seconds where
  the capture's lowest ankle is at its floor contact;
- the centre: correlation per axis of our hips' midpoint, and of our センター keys,
  with the capture's root joint.

Used by ``benchmarks/bench_bvh.py`` (all shared takes) and by the Blender test
``tests/blender/test_bvh_import.py`` (a few takes).  Needs the ``bpy`` module.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

#: The shared CMU takes' joint names (Poser / Second Life) for the measured points.
POSER_JOINTS = {"hip": "hip", "neck": "neck", "head": "head",
                "arm.L": "lShldr", "elbow.L": "lForeArm", "wrist.L": "lHand",
                "arm.R": "rShldr", "elbow.R": "rForeArm", "wrist.R": "rHand",
                "leg.L": "lThigh", "knee.L": "lShin", "ankle.L": "lFoot",
                "leg.R": "rThigh", "knee.R": "rShin", "ankle.R": "rFoot"}
#: The same points on the standard skeleton.
STANDARD_JOINTS = {"neck": "首", "head": "頭", "arm.L": "左腕", "elbow.L": "左ひじ", "wrist.L": "左手首",
                   "arm.R": "右腕", "elbow.R": "右ひじ", "wrist.R": "右手首", "leg.L": "左足", "knee.L": "左ひざ",
                   "ankle.L": "左足首", "leg.R": "右足", "knee.R": "右ひざ", "ankle.R": "右足首"}
#: A second whose capture's lowest ankle is within this (MMD units) of its floor contact touches the floor.
FOOT_CONTACT_UNITS = 0.1
#: Limb name -> (from point, to point).
LIMBS = {"upper arm L": ("arm.L", "elbow.L"), "forearm L": ("elbow.L", "wrist.L"),
         "upper arm R": ("arm.R", "elbow.R"), "forearm R": ("elbow.R", "wrist.R"),
         "thigh L": ("leg.L", "knee.L"), "shin L": ("knee.L", "ankle.L"),
         "thigh R": ("leg.R", "knee.R"), "shin R": ("knee.R", "ankle.R"),
         "head": ("neck", "head")}


def blender_joint_tracks(bvh_path, frames: np.ndarray, names) -> dict[str, np.ndarray]:
    """World positions (T, 3) of the named joints at Blender ``frames (T,)`` after Blender's own
    BVH import (Y up, -Z forward, no frame-rate scaling), on a fresh empty scene."""
    import bpy  # first: addon_utils is on the path once bpy is imported
    import addon_utils

    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("io_anim_bvh", default_set=False)
    bpy.ops.import_anim.bvh(filepath=str(bvh_path), use_fps_scale=False, update_scene_fps=False,
                            update_scene_duration=True, rotate_mode="NATIVE", axis_forward="-Z", axis_up="Y")
    obj = bpy.context.active_object
    pbs = obj.pose.bones
    index = [pbs.find(n) for n in names]
    world = np.array(obj.matrix_world)
    heads = np.zeros(len(pbs) * 3, dtype=np.float32)
    out = np.zeros((len(frames), len(names), 3))
    scene = bpy.context.scene
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        pbs.foreach_get("head", heads)
        h = heads.reshape(-1, 3)[index].astype(float)
        out[i] = h @ world[:3, :3].T + world[:3, 3]
    bpy.data.objects.remove(obj)
    return {n: out[:, k] for k, n in enumerate(names)}


def converted_vmd_joints(bvh_path, folder) -> tuple[np.ndarray, np.ndarray]:
    """Our ``convert`` of the take, read back and baked (FK, IK off): joints (F, 26, 3) MMD units
    at VMD frames 0..F-1, and the centre's pose offset (F, 3)."""
    from machinedancing.core.motion import bake, vmd_file
    from machinedancing.core.pipeline import capture_dance, write_dance_vmd

    out = Path(folder) / (Path(bvh_path).stem + ".vmd")
    write_dance_vmd(capture_dance(bvh_path), out)
    baked = bake.bake_motion(vmd_file.read_vmd(out))
    return np.asarray(baked.joints, dtype=float), np.asarray(baked.pose[:, :3], dtype=float)


def _body_axes(hip_l, hip_r, neck):
    """(T, 3, 3) rows right, up, forward of the body frame (right-handed coordinates)."""
    origin = 0.5 * (hip_l + hip_r)
    up = neck - origin
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    right = hip_r - hip_l
    right -= np.sum(right * up, axis=1, keepdims=True) * up
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    forward = np.cross(up, right)
    return np.stack([right, up, forward], axis=1)


def limb_directions(points: dict) -> tuple[dict, np.ndarray]:
    """Unit limb directions (T, 3) in the body frame, and the frame's axes (T, 3, 3), from
    points name -> (T, 3) in right-handed world coordinates."""
    axes = _body_axes(points["leg.L"], points["leg.R"], points["neck"])
    out = {}
    for limb, (a, b) in LIMBS.items():
        d = points[b] - points[a]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        out[limb] = np.einsum("tij,tj->ti", axes, d)
    return out, axes


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(u * v, axis=1), -1.0, 1.0)))


def compare_take(bvh_path, joint_names: dict = POSER_JOINTS) -> dict:
    """Figures for one take (see the module docstring): per limb median / p95 (degrees) and the
    left/right, feet and centre checks."""
    from machinedancing.core.motion.bvh import read_bvh
    from machinedancing.core.motion.skeleton import STANDARD

    motion = read_bvh(bvh_path)
    with tempfile.TemporaryDirectory(prefix="md-bvh-ref-") as folder:
        joints, centre = converted_vmd_joints(bvh_path, folder)
    F = joints.shape[0]
    bvh_frames = np.round(np.arange(F) / 30.0 / motion.frame_time).astype(int)
    keep = bvh_frames < motion.num_frames
    bvh_frames, joints, centre = bvh_frames[keep], joints[keep], centre[keep]
    ref = blender_joint_tracks(bvh_path, 1 + bvh_frames, list(joint_names.values()))
    ref_points = {k: ref[n] for k, n in joint_names.items()}
    # ours in Blender's axes: (x, y, z)_MMD -> (x, z, y), a reflection into right-handed coordinates
    ours = {k: joints[:, STANDARD.index(n)][:, [0, 2, 1]] for k, n in STANDARD_JOINTS.items()}
    ref_dirs, ref_axes = limb_directions(ref_points)
    our_dirs, our_axes = limb_directions(ours)
    figures = {"frames": int(F)}
    for limb in LIMBS:
        err = _angle_deg(ref_dirs[limb], our_dirs[limb])
        figures[f"{limb} median"] = float(np.median(err))
        figures[f"{limb} p95"] = float(np.percentile(err, 95))
    # left / right: the body's right axis in the world, ours against Blender's
    figures["right axis angle max"] = float(_angle_deg(ref_axes[:, 0], our_axes[:, 0]).max())
    for side, other in (("L", "R"), ("R", "L")):
        own = _angle_deg(ref_dirs[f"upper arm {side}"], our_dirs[f"upper arm {side}"])
        crossed = _angle_deg(ref_dirs[f"upper arm {other}"], our_dirs[f"upper arm {side}"])
        figures[f"upper arm {side} closer to the other side (fraction)"] = float(np.mean(crossed < own))
    # feet, per second: our lowest ankle against the capture's (scaled onto the rest ankle height,
    # its floor contact = the 1st percentile of its frames' lower ankle, as the converter places it)
    ankles = joints[:, [STANDARD.index("左足首"), STANDARD.index("右足首")], 1].min(axis=1)
    ref_ankles = np.minimum(ref_points["ankle.L"][:, 2], ref_points["ankle.R"][:, 2])
    rest_ankle = float(STANDARD.rest_heads[STANDARD.index("左足首"), 1])
    scale = _leg_length_ratio(ref_points)
    contact = float(np.percentile(ref_ankles, 1.0))
    seconds = F // 30
    ours_low = np.array([ankles[30 * s:30 * (s + 1)].min() for s in range(seconds)]) - rest_ankle
    ref_low = np.array([(ref_ankles[30 * s:30 * (s + 1)].min() - contact) * scale for s in range(seconds)])
    touching = np.abs(ref_low) <= FOOT_CONTACT_UNITS
    figures["feet: largest per-second difference from the capture's lowest ankle (units)"] = float(
        np.abs(ours_low - ref_low).max())
    figures["seconds with the capture's feet at its floor contact"] = int(touching.sum())
    figures["of them, ours within 0.3 units of the rest ankle height (fraction)"] = float(
        np.mean(np.abs(ours_low[touching]) <= 0.3)) if touching.any() else 1.0
    figures["largest deviation of our lowest ankle there (units)"] = float(
        np.abs(ours_low[touching]).max()) if touching.any() else 0.0
    # centre: the hips' midpoint against the capture's root joint, and our センター key path
    # against the same root, per axis (ours in Blender axes)
    root = ref_points["hip"]
    ours_mid = 0.5 * (ours["leg.L"] + ours["leg.R"])
    ours_centre = centre[:, [0, 2, 1]]
    for axis, name in enumerate(("x", "y (depth)", "z (height)")):
        figures[f"centre: hips' midpoint vs root, correlation {name}"] = float(
            np.corrcoef(ours_mid[:, axis], root[:, axis])[0, 1])
        figures[f"centre: センター keys vs root, correlation {name}"] = float(
            np.corrcoef(ours_centre[:, axis], root[:, axis])[0, 1])
    return figures


def _leg_length_ratio(ref_points: dict) -> float:
    """Standard leg length / the capture's (measured on its first sampled frame)."""
    from machinedancing.core.motion.retarget import standard_leg_length

    hip, knee, ankle = (ref_points[k][0] for k in ("leg.L", "knee.L", "ankle.L"))
    return standard_leg_length() / float(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
