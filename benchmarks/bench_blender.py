# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender side: bulk keyframe writing vs keyframe_insert, VMD import / export of wavefile_v2.vmd.

Runs on the ``bpy`` module of the environment (``.venv``: Blender 5.0).  Times are
the best of a few runs (wall clock), each on a fresh factory-settings scene.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import shared_data_dir

FPS = 30
MINUTES = 3
SLICE_FRAMES = 150   # keyframe_insert is timed on this many frames and scaled up


def _fresh_scene():
    import bpy

    import machinedancing

    if not hasattr(bpy.types.Scene, "machinedancing"):
        machinedancing.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def _dance_pose(T: int, seed: int = 0) -> np.ndarray:
    """(T, 79) a smooth synthetic dance in core conventions."""
    from machinedancing.core.motion import quat

    rng = np.random.default_rng(seed)
    t = np.arange(T) / FPS
    pose = np.zeros((T, 79))
    pose[:, :3] = np.sin(2 * np.pi * 0.5 * t)[:, None] * rng.uniform(0.3, 1.0, 3)
    for k in range(19):
        ang = 0.6 * np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * t + rng.uniform(0, 6))
        pose[:, 3 + 4 * k:7 + 4 * k] = quat.from_axis_angle(np.broadcast_to(rng.normal(size=3), (T, 3)), ang)
    return pose


def _insert_keys(obj, channels, frames) -> None:
    """The per-key way: set each bone's value and keyframe_insert it, frame by frame."""
    pbs = obj.pose.bones
    for i, f in enumerate(frames):
        for bone, ch in channels.items():
            pb = pbs[bone]
            x, y, z, w = ch.rotation[i]
            pb.rotation_quaternion = (w, x, y, z)
            pb.keyframe_insert("rotation_quaternion", frame=float(f), group=bone)
            if ch.location is not None:
                pb.location = ch.location[i]
                pb.keyframe_insert("location", frame=float(f), group=bone)


def bench_keyframe_writing() -> dict[str, float]:
    """A 3-minute dance (20 bones + the centre's location, 30 fps) written as keys.

    foreach_set: ``pose_keyframes.write_pose_keyframes`` (retargeting included) and the key
    writing alone (``keyframes.write_action`` on precomputed channels); keyframe_insert:
    the same channels key by key on a slice, scaled to the whole dance.
    """
    from machinedancing.blender import keyframes, pose_keyframes
    from machinedancing.blender.armature import create_standard_armature
    from machinedancing.blender.retarget import Retarget, RigRest, auto_map

    T = MINUTES * 60 * FPS
    pose = _dance_pose(T)
    best_total, best_keys = float("inf"), float("inf")
    for _ in range(3):  # wall time, best of 3
        _fresh_scene()
        obj = create_standard_armature(with_mannequin=False)
        t0 = time.perf_counter()
        pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, action_name="bench")
        best_total = min(best_total, time.perf_counter() - t0)
        retarget = Retarget(RigRest.from_object(obj), auto_map(obj.data.bones.keys()))
        channels = retarget.solve_pose(pose)
        curves = keyframes.channel_curves(channels, np.arange(1, T + 1, dtype=float))
        t0 = time.perf_counter()
        keyframes.write_action(obj, "bench keys", curves)
        best_keys = min(best_keys, time.perf_counter() - t0)
    n_keys = sum(len(c.frames) for c in curves)
    best_reduced = float("inf")
    for _ in range(2):
        _fresh_scene()
        obj = create_standard_armature(with_mannequin=False)
        t0 = time.perf_counter()
        action = pose_keyframes.write_pose_keyframes(obj, pose, frame_start=1, density="REDUCED", action_name="bench")
        best_reduced = min(best_reduced, time.perf_counter() - t0)
    reduced_keys = sum(len(fc.keyframe_points) for fc in keyframes.action_fcurves(action, obj))
    _fresh_scene()
    obj = create_standard_armature(with_mannequin=False)
    slice_channels = retarget.solve_pose(pose[:SLICE_FRAMES])
    t0 = time.perf_counter()
    _insert_keys(obj, slice_channels, np.arange(1, SLICE_FRAMES + 1))
    t_slice = time.perf_counter() - t0
    t_insert = t_slice * T / SLICE_FRAMES
    return {
        "3-min dance: keys written (20 bones x 4 + 3 location curves)": float(n_keys),
        "foreach_set: write_pose_keyframes incl. retarget (s)": best_total,
        "foreach_set: key writing only (s)": best_keys,
        f"keyframe_insert: measured on {SLICE_FRAMES} frames, scaled to 3 min (s)": t_insert,
        "speed-up of foreach_set over keyframe_insert (key writing, x)": t_insert / best_keys,
        "reduced keys: write_pose_keyframes incl. reduction + retarget (s)": best_reduced,
        "  keys written (reduced, all curves)": float(reduced_keys),
    }


def _wavefile() -> Path | None:
    data = shared_data_dir()
    path = data / "mmd" / "wavefile_v2.vmd" if data is not None else None
    if path is None or not path.is_file():
        print("    skipped: wavefile_v2.vmd not found (../shared/data/mmd is absent; "
              "set MACHINEDANCING_SHARED_DATA to run this benchmark)")
        return None
    return path


def bench_vmd_import_export() -> dict[str, float]:
    """Seconds to import wavefile_v2.vmd (2,810 frames) onto a new standard armature, and to export it.

    Import = read + core bake (IK, folded bones) + retarget + keys (against mmd_tools in the same
    process: bench_import.py).  The core's share (read + bake) is given too.
    """
    from machinedancing.blender import vmd_export, vmd_import
    from machinedancing.core.motion import bake, vmd_file

    path = _wavefile()
    if path is None:
        return {}
    _fresh_scene()
    vmd_import.import_vmd(path)  # warm caches (imports, numba-free)
    best = {k: float("inf") for k in ("import", "import cpu", "core", "core cpu", "export", "export cpu")}
    keys = dense = 0

    def timed(name, fn):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best[name] = min(best[name], time.perf_counter() - w0)
        best[name + " cpu"] = min(best[name + " cpu"], time.process_time() - c0)
        return out

    def core_only():
        motion = vmd_file.read_vmd(path)
        last = max(int(t.frames.max()) for t in motion.bone_tracks().values())
        bake.bake_motion(motion, frames=np.arange(last + 1, dtype=float))

    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(3):
            _fresh_scene()
            result = timed("import", lambda: vmd_import.import_vmd(path))
            keys, dense = result.sparse_keys, result.dense_keys
            timed("core", core_only)
            timed("export", lambda: vmd_export.export_vmd(result.armature, Path(tmp) / "out.vmd"))
    return {
        "wavefile_v2.vmd import onto a new standard armature, wall (s)": best["import"],
        "wavefile_v2.vmd import, CPU time (s)": best["import cpu"],
        "  of which core read + bake at every frame, CPU (s)": best["core cpu"],
        "  keys written": float(keys),
        "  keys a key per frame per channel would be": float(dense),
        "export of the imported action back to VMD, wall (s)": best["export"],
        "export, CPU time (s)": best["export cpu"],
    }
