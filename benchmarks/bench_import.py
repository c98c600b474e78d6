# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD import speed against mmd_tools, in the same Blender process, onto the same armatures.

For ``wavefile_v2.vmd`` and ``suki_yuki_maji_magic.vmd`` (../shared/data/mmd): the best of
five wall times of our import and of mmd_tools' (alternating; five, not three, since this
2-core VM's scheduling spikes can hold one import back by 30-60 %) (``bpy.ops.mmd_tools.import_vmd``, scale
0.08), each onto a fresh copy of the same armature: our standard armature, and the standard
model as mmd_tools imports a PMX (armature with IK constraints, mesh, morphs).  Where our
time goes (read, bake, retarget, keys, write) is given for the standard armature.  mmd_tools
comes from ../shared/tools (see benchmarks/mmd_tools_peer.py); without it only our times are
given, and the benchmark says why.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.common import shared_dance_path
from benchmarks.mmd_tools_peer import import_model, import_vmd, load, make_active, standard_model_pmx, unload

DANCES = ("wavefile_v2.vmd", "suki_yuki_maji_magic.vmd")
REPEAT = 5


def _fresh(target: str, pmx: Path | None):
    import bpy

    import machinedancing
    from machinedancing.blender.armature import create_standard_armature

    if not hasattr(bpy.types.Scene, "machinedancing"):
        machinedancing.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if target == "standard":
        obj = create_standard_armature()
        make_active(obj)
        return obj
    return import_model(pmx)


def bench_vmd_import_vs_mmd_tools() -> dict[str, float]:
    from machinedancing.blender import vmd_import

    paths = [shared_dance_path(n) for n in DANCES]
    if any(p is None for p in paths):
        return {}
    _fresh("standard", None)                 # registers the add-on on a clean scene
    peer, why = load()
    if peer is None:
        print(f"    mmd_tools not run: {why}; only our own times")
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        pmx = standard_model_pmx(Path(tmp) / "standard.pmx") if peer is not None else None
        targets = ["standard"] + (["mmd_tools model"] if peer is not None else [])
        for path in paths:
            for target in targets:
                ours, theirs, phases = float("inf"), float("inf"), {}
                vmd_import.import_vmd(path, _fresh(target, pmx))          # warm caches
                for _ in range(REPEAT):
                    obj = _fresh(target, pmx)
                    timings: dict = {}
                    t0 = time.perf_counter()
                    vmd_import.import_vmd(path, obj, timings=timings)
                    took = time.perf_counter() - t0
                    if took < ours:
                        ours, phases = took, timings
                    if peer is not None:
                        _fresh(target, pmx)
                        t0 = time.perf_counter()
                        import_vmd(path)
                        theirs = min(theirs, time.perf_counter() - t0)
                name = f"{path.stem} onto {target}"
                figures[f"{name}: ours (s)"] = ours
                if peer is not None:
                    figures[f"{name}: mmd_tools (s)"] = theirs
                    figures[f"{name}: speed-up over mmd_tools (x)"] = theirs / ours
                if target == "standard":
                    for phase, seconds in phases.items():
                        figures[f"  {path.stem}, ours: {phase} (s)"] = seconds
    unload()
    return figures
