# SPDX-License-Identifier: GPL-3.0-or-later
"""core/ must run without Blender: importing every core module (every stage folder) never loads bpy."""
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "addon" / "machinedancing" / "core"


def _core_modules() -> list[str]:
    """Dotted names under machinedancing.core of every module, stage folders included."""
    names = []
    for path in CORE.rglob("*.py"):
        parts = path.relative_to(CORE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts:
            names.append(".".join(parts))
    return sorted(names)


def test_every_stage_folder_is_seen():
    modules = _core_modules()
    for stage in ("motion", "music", "model", "evaluation", "cli"):
        assert any(m.startswith(stage + ".") for m in modules), stage
    assert len(modules) > 50


def test_importing_every_core_module_does_not_load_bpy():
    modules = _core_modules()
    code = ("import importlib, sys\n"
            f"for m in {modules!r}: importlib.import_module('machinedancing.core.' + m)\n"
            "bad = [m for m in sys.modules if m == 'bpy' or m.startswith(('bpy.', 'mathutils', 'bmesh'))]\n"
            "assert not bad, bad\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={"PYTHONPATH": str(CORE.parents[1])})
    assert proc.returncode == 0, proc.stderr


def test_no_core_source_mentions_bpy_imports():
    for path in CORE.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for line in text.splitlines():
            stripped = line.strip()
            assert not stripped.startswith(("import bpy", "from bpy", "import mathutils", "from mathutils")), (
                f"{path.relative_to(CORE)} imports Blender: {stripped}")
