# SPDX-License-Identifier: GPL-3.0-or-later
"""VMD read / write / sampling speed on the longest shared dance (suki_yuki_maji_magic.vmd, 207 s)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from benchmarks.common import best_cpu_of, best_of, shared_dance_path

DANCE = "suki_yuki_maji_magic.vmd"


def bench_read_write() -> dict[str, float]:
    """Seconds to read (parse) and to write (serialise + atomic write) the dance; bytes identical."""
    from machinedancing.core.motion import vmd_file

    path = shared_dance_path(DANCE)
    if path is None:
        return {}
    motion = vmd_file.read_vmd(path)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "copy.vmd"
        read_s = best_of(lambda: vmd_file.read_vmd(path), repeat=5)
        write_s = best_of(lambda: vmd_file.write_vmd(motion, out), repeat=5)
        identical = out.read_bytes() == path.read_bytes()
    tracks_s = best_of(motion.bone_tracks, repeat=5)
    read_cpu = best_cpu_of(lambda: vmd_file.read_vmd(path), repeat=5)
    return {
        "read suki_yuki_maji_magic.vmd (s)": read_s,
        "read suki_yuki_maji_magic.vmd (CPU s)": read_cpu,
        "write suki_yuki_maji_magic.vmd (s)": write_s,
        "bone_tracks() of it (s)": tracks_s,
        "bone keys": float(motion.bones.shape[0]),
        "write(read(f)) byte-identical (1 = yes)": float(identical),
    }


def bench_sample_tracks() -> dict[str, float]:
    """Seconds to sample its bone tracks at every frame (30 fps): 60 bones, and all of them."""
    from machinedancing.core.motion import curves, vmd_file

    path = shared_dance_path(DANCE)
    if path is None:
        return {}
    tracks = list(vmd_file.read_vmd(path).bone_tracks().values())
    last = max(int(t.frames[-1]) for t in tracks)
    frames = np.arange(last + 1, dtype=float)
    busiest = sorted(tracks, key=len, reverse=True)[:60]
    return {
        "frames sampled": float(frames.shape[0]),
        "sample 60 busiest bone tracks at 30 fps (s)": best_of(lambda: curves.sample_tracks(busiest, frames)),
        "sample 60 busiest bone tracks at 30 fps (CPU s)": best_cpu_of(lambda: curves.sample_tracks(busiest, frames)),
        f"sample all {len(tracks)} bone tracks at 30 fps (s)": best_of(lambda: curves.sample_tracks(tracks, frames)),
        f"sample all {len(tracks)} bone tracks at 30 fps (CPU s)": best_cpu_of(
            lambda: curves.sample_tracks(tracks, frames)),
    }


def bench_bad_file_refusal() -> dict[str, float]:
    """Seconds until a bad VMD is refused: in-process, and as a whole CLI process (exit code 2).

    The CLI figure includes starting Python; the structure check runs before
    numpy is imported (core/motion/vmd_layout.py), so numpy's import time is not in it.
    """
    import struct
    import subprocess
    import sys

    from machinedancing.core.motion import vmd, vmd_file
    from machinedancing.core.errors import VmdFormatError

    truncated = vmd.SIGNATURE_V2.ljust(30, b"\0") + b"m".ljust(20, b"\0") + struct.pack("<I", 0xFFFFFFF0)

    def parse_in_process():
        try:
            vmd_file.parse_vmd(truncated)
        except VmdFormatError:
            return
        raise AssertionError("the truncated file was accepted")

    with tempfile.TemporaryDirectory() as tmp:
        bad = Path(tmp) / "bad.vmd"
        bad.write_bytes(truncated)

        def run_cli():
            code = subprocess.run([sys.executable, "-m", "machinedancing", "vmd", "info", str(bad)],
                                  capture_output=True).returncode
            assert code == 2, code

        cli_s = best_of(run_cli, repeat=5)
        python_s = best_of(lambda: subprocess.run([sys.executable, "-c", "pass"], check=True), repeat=5)
    return {
        "bad VMD refused, in-process parse (s)": best_of(parse_in_process, repeat=20),
        "bad VMD refused, whole CLI process incl. Python start-up (s, target < 0.1)": cli_s,
        "  of which starting a bare Python (s)": python_s,
    }
