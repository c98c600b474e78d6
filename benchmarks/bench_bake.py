# SPDX-License-Identifier: GPL-3.0-or-later
"""Baking speed: suki_yuki_maji_magic.vmd (207 s of dance, 6213 frames) to the 79-d pose at 30 fps.

Target: under 2 s on the project's 2-core machine, reading excluded (reported
separately).  CPU time of this process is given beside wall time: on a shared
machine the wall time also counts the other jobs' turns.
"""
from __future__ import annotations

import numpy as np

from benchmarks.common import best_cpu_of, best_of, shared_dance_path, shared_data_dir

DANCE = "suki_yuki_maji_magic.vmd"


def bench_bake_suki_yuki() -> dict[str, float]:
    """Seconds to bake the longest shared dance at 30 fps (read excluded), and its parts."""
    from machinedancing.core.motion import bake, vmd, vmd_file

    path = shared_dance_path(DANCE)
    if path is None:
        return {}
    read_s = best_of(lambda: vmd_file.read_vmd(path), repeat=3)
    motion = vmd_file.read_vmd(path)
    baked = bake.bake_motion(motion)                      # warm-up (imports, rig)
    wall = best_of(lambda: bake.bake_motion(motion), repeat=3)
    cpu = best_cpu_of(lambda: bake.bake_motion(motion), repeat=3)
    # the IK part: the same motion with its four IK bones switched off
    ik_off = {n: False for n in ("左足ＩＫ", "右足ＩＫ", "左つま先ＩＫ", "右つま先ＩＫ")}
    off = vmd.VmdMotion.from_bone_tracks(motion.bone_tracks(), ik_enabled=ik_off)
    fk_only_cpu = best_cpu_of(lambda: bake.bake_motion(off), repeat=3)
    grid = np.sort(np.random.default_rng(0).uniform(0.0, baked.frames[-1], baked.frames.shape[0]))
    frac_cpu = best_cpu_of(lambda: bake.bake_motion(motion, frames=grid), repeat=3)
    return {
        "read suki_yuki_maji_magic.vmd (s)": read_s,
        "bake it at 30 fps, 6213 frames (s, target < 2)": wall,
        "bake it at 30 fps (CPU s)": cpu,
        "  of which IK (CPU s, bake minus bake with IK off)": cpu - fk_only_cpu,
        "bake at 6213 random fractional frames (CPU s)": frac_cpu,
        "frames baked": float(baked.frames.shape[0]),
    }


def bench_ik_knee_step_modes() -> dict[str, float]:
    """Ankle-goal error on the shared dances' reachable leg-frames: the default "reach" knee step
    against the reference players' "aim" step, both with MMD's 40 sweeps (why "reach" is default)."""
    import functools

    from machinedancing.core.motion import bake, ik, vmd_file
    from machinedancing.core.motion.skeleton import STANDARD as S

    data = shared_data_dir()
    if data is None:
        print("    skipped: ../shared/data is absent")
        return {}
    h = S.rest_heads
    thigh = np.linalg.norm(h[S.index("左ひざ")] - h[S.index("左足")])
    shin = np.linalg.norm(h[S.index("左足首")] - h[S.index("左ひざ")])
    figures: dict[str, float] = {}
    solve = ik.solve_ccd_cm                # what the bake calls
    try:
        for mode in ("reach", "aim"):
            ik.solve_ccd_cm = functools.partial(solve, hinge_step=mode)
            errors = []
            for name in ("wavefile_v2.vmd", "galaxias_miku_v2.vmd", "magic_of_xyz.vmd", DANCE):
                baked = bake.bake_motion(vmd_file.read_vmd(data / "mmd" / name))
                for side in "左右":
                    hip = baked.joints[:, S.index(side + "足")]
                    goal = baked.joints[:, S.index(side + "足ＩＫ")]
                    d = np.linalg.norm(goal - hip, axis=1)
                    within = (d < thigh + shin - 0.05) & (d > abs(thigh - shin) + 0.05)
                    errors.append(np.linalg.norm(baked.joints[within, S.index(side + "足首")] - goal[within], axis=1))
            e = np.concatenate(errors)
            figures[f"{mode}: median ankle-goal error, 4 dances (MMD units)"] = float(np.median(e))
            figures[f"{mode}: max ankle-goal error (MMD units)"] = float(e.max())
            figures[f"{mode}: leg-frames off by > 0.05 units"] = float((e > 0.05).sum())
    finally:
        ik.solve_ccd_cm = solve
    return figures
