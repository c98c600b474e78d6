# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion capture: ``convert`` speed on a 20 s take, and the conversion of all shared CMU salsa takes
against Blender's own BVH importer (benchmarks/bvh_reference.py).

Target: ``convert`` of a 20 s take under 1 s (read, retarget, write the VMD).  The take is
61_09 (21.4 s, 2575 frames at 120 fps, the longest), timed as ``convert`` runs it in-process
(best of 3, wall and CPU) and as a fresh ``python -m machinedancing convert`` process (interpreter
and numpy start-up included).  CPU time is steadier than wall time on a shared machine.
"""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import ROOT, best_cpu_of, best_of, shared_data_dir

TAKE = "61_09_scaled.bvh"


def _salsa() -> Path | None:
    data = shared_data_dir()
    folder = data / "mocap" / "cmu_salsa" if data is not None else None
    if folder is None or not folder.is_dir():
        print("    skipped: ../shared/data/mocap/cmu_salsa is absent (set MACHINEDANCING_SHARED_DATA)")
        return None
    return folder


def bench_convert_20s_take() -> dict[str, float]:
    """Seconds to convert the shared 21.4 s take to a VMD, and its parts."""
    from machinedancing.core.motion.bvh import read_bvh
    from machinedancing.core.motion.bvh_retarget import CaptureRetarget, map_capture_joints, sample_times
    from machinedancing.core.pipeline import capture_dance, write_dance_vmd

    folder = _salsa()
    if folder is None:
        return {}
    path = folder / TAKE
    with tempfile.TemporaryDirectory(prefix="md-bench-bvh-") as tmp:
        out = Path(tmp) / "take.vmd"

        def convert():
            write_dance_vmd(capture_dance(path), out)

        convert()                                                         # warm-up (imports)
        wall = best_of(convert, repeat=3)
        cpu = best_cpu_of(convert, repeat=3)
        motion = read_bvh(path)
        read_s = best_of(lambda: read_bvh(path), repeat=3)
        capture = CaptureRetarget(motion, map_capture_joints(motion))
        setup_s = best_of(lambda: CaptureRetarget(motion, map_capture_joints(motion)), repeat=3)
        times = sample_times(capture, 30.0)
        pose_s = best_of(lambda: capture.poses_at(times), repeat=3)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "addon"), str(ROOT)]))
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "machinedancing", "convert", str(path), "-o", str(out)], check=True,
                       env=env, capture_output=True)
        process_s = time.perf_counter() - t0
    duration = motion.duration
    return {
        "capture seconds (61_09)": duration,
        "convert in-process: read + retarget + write VMD (s, target < 1 for 20 s)": wall,
        "convert in-process (CPU s)": cpu,
        "  of which read the BVH (s)": read_s,
        "  of which map + rest geometry + floor (s)": setup_s,
        "  of which poses at 30 fps (s)": pose_s,
        "convert in-process per 20 s of capture (s)": wall * 20.0 / duration,
        "python -m machinedancing convert, a fresh process (s)": process_s,
    }


def bench_bvh_against_blender_importer() -> dict[str, float]:
    """All shared takes: our converted VMD's FK against Blender's BVH importer (worst take per figure)."""
    from benchmarks.bvh_reference import LIMBS, compare_take

    folder = _salsa()
    if folder is None:
        return {}
    rows = {}
    for path in sorted(folder.glob("*.bvh")):
        with contextlib.redirect_stdout(io.StringIO()):                 # Blender's importer prints
            rows[path.name[:5]] = compare_take(path)
    figures = {"takes measured": float(len(rows)),
               "frames measured (30 fps)": float(sum(r["frames"] for r in rows.values()))}
    for limb in LIMBS:
        figures[f"{limb}: worst take's median (deg, target < 3)"] = max(r[f"{limb} median"] for r in rows.values())
        figures[f"{limb}: worst take's p95 (deg, target < 8)"] = max(r[f"{limb} p95"] for r in rows.values())
    figures["body right axis vs Blender's, worst frame (deg)"] = max(r["right axis angle max"] for r in rows.values())
    figures["upper arm nearer the other side's, worst take (fraction of frames)"] = max(
        max(r["upper arm L closer to the other side (fraction)"], r["upper arm R closer to the other side (fraction)"])
        for r in rows.values())
    figures["feet: worst per-second difference from the capture's lowest ankle (units)"] = max(
        r["feet: largest per-second difference from the capture's lowest ankle (units)"] for r in rows.values())
    contact = [r for r in rows.values() if r["seconds with the capture's feet at its floor contact"]]
    figures["seconds with the capture's feet at its floor contact (all takes)"] = float(sum(
        r["seconds with the capture's feet at its floor contact"] for r in contact))
    figures["  of them, ours within 0.3 units of the rest ankle height (fraction)"] = float(np.average(
        [r["of them, ours within 0.3 units of the rest ankle height (fraction)"] for r in contact],
        weights=[r["seconds with the capture's feet at its floor contact"] for r in contact]))
    figures["  largest deviation there (units)"] = max(r["largest deviation of our lowest ankle there (units)"]
                                                       for r in contact)
    for axis in ("x", "y (depth)", "z (height)"):
        figures[f"centre: hips' midpoint vs root, worst correlation {axis}"] = min(
            r[f"centre: hips' midpoint vs root, correlation {axis}"] for r in rows.values())
        figures[f"centre: センター keys vs root, worst correlation {axis}"] = min(
            r[f"centre: センター keys vs root, correlation {axis}"] for r in rows.values())
    return figures
