# SPDX-License-Identifier: GPL-3.0-or-later
"""A bad VMD is refused by the CLI before numpy (or anything heavy) is imported.

The issue asks for the clean error within 100 ms; importing numpy alone takes
longer than that here, so the structure check (core/motion/vmd_layout.py) runs first,
with ``struct`` only.  Timing is the benchmarks' business; this checks the
mechanism: no numpy in sys.modules when the error is printed.
"""
import struct
import subprocess
import sys

import pytest

from machinedancing.core.motion.vmd_layout import SIGNATURE_V2, scan_vmd

PROBE = r"""
import runpy, sys
sys.argv = ["machinedancing"] + sys.argv[1:]
try:
    runpy.run_module("machinedancing", run_name="__main__", alter_sys=True)
except SystemExit as exit:
    code = exit.code
heavy = sorted(m for m in ("numpy", "scipy", "librosa") if m in sys.modules)
print("HEAVY=" + ",".join(heavy), "CODE=" + str(code), file=sys.stderr)
"""


def header(name=b"model"):
    return SIGNATURE_V2.ljust(30, b"\0") + name.ljust(20, b"\0")


BAD_FILES = {
    "garbage": b"this is not a motion file at all, not even close",
    "empty": b"",
    "truncated header": SIGNATURE_V2[:10],
    "huge bone count": header() + struct.pack("<I", 0xFFFFFFF0) + b"\0" * 200,
    "ends in morph count": header() + struct.pack("<I", 0) + b"\0\0",
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("command", [["vmd", "info"], ["vmd", "copy"], ["bake"]])
def test_bad_vmd_is_refused_without_importing_numpy(tmp_path, kind, command):
    path = tmp_path / "bad.vmd"
    path.write_bytes(BAD_FILES[kind])
    out = tmp_path / ("out.npz" if command == ["bake"] else "out.vmd")
    args = command + [str(path)] + ([str(out)] if command == ["vmd", "copy"] else
                                     ["-o", str(out)] if command == ["bake"] else [])
    proc = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True)
    lines = proc.stderr.strip().splitlines()
    assert lines[-1] == "HEAVY= CODE=2", proc.stderr
    assert len(lines) == 2 and lines[0].startswith("machinedancing: error: ") and str(path) in lines[0]
    assert "section" in lines[0] and "byte" in lines[0]
    assert not out.exists()


def test_scan_reports_where_each_section_lies():
    data = header() + struct.pack("<I", 2) + b"\1" * 222 + struct.pack("<I", 1) + b"\2" * 23
    layout = scan_vmd(data)
    assert (layout.version, layout.header_end, layout.section_count, layout.end) == (2, 50, 2, len(data))
    assert layout.sections == [(2, 54), (1, 54 + 222 + 4)]
