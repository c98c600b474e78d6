# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension installs and enables as a user's would, on this Blender (5.0 and 4.2 LTS).

The package is built into a zip with Blender's own extension tool (``blender_ext.py build``,
what ``blender --command extension build`` runs), checked with ``validate``, then installed
with ``bpy.ops.extensions.package_install_files`` into a fresh user folder
(``BLENDER_USER_RESOURCES`` points at a temporary directory, so the real one is untouched) in
a separate process.  There the add-on must be enabled as ``bl_ext.user_default.machinedancing``
from the installed copy -- not from this checkout, which is taken off ``sys.path`` first, so an
absolute import of ``machinedancing`` would fail -- its operators and panels registered, the
panels must draw (layout_recorder checks every call against Blender's RNA), an operator must
work, and uninstalling must unregister everything.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import bpy

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PACKAGE = ROOT / "addon" / "machinedancing"

PANELS = ("VIEW3D_PT_machinedancing", "VIEW3D_PT_machinedancing_bones", "VIEW3D_PT_machinedancing_files")
OPERATORS = ("create_armature", "import_vmd", "export_vmd", "detect_beats", "halve_tempo", "double_tempo", "shift_bars",
             "generate_dance", "train_model")

INSTALL_SCRIPT = r'''
import json, os, sys
from types import SimpleNamespace
checkout_addon = os.path.abspath(sys.argv[2])
sys.path[:] = [p for p in sys.path if os.path.abspath(p) != checkout_addon]
import bpy
sys.path.insert(0, sys.argv[3])          # tests/blender, for layout_recorder only
from layout_recorder import RecordingLayout

report = {}
user_repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == "user_default")
report["repo_dir"] = user_repo.directory
result = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                                  enable_on_install=True)
report["install"] = sorted(result)
report["addons"] = sorted(bpy.context.preferences.addons.keys())
module = sys.modules.get("bl_ext.user_default.machinedancing")
report["module_file"] = getattr(module, "__file__", None)
report["checkout_imported"] = sorted(n for n in sys.modules if n == "machinedancing" or n.startswith("machinedancing."))
report["operators"] = {}
for name in %(operators)r:
    try:
        getattr(bpy.ops.machinedancing, name).get_rna_type()
        report["operators"][name] = True
    except KeyError:
        report["operators"][name] = False
report["panels"] = {}
for name in %(panels)r:
    cls = getattr(bpy.types, name, None)
    if cls is None:
        report["panels"][name] = "missing"
        continue
    layout = RecordingLayout()
    cls.draw(SimpleNamespace(layout=layout), bpy.context)
    report["panels"][name] = len(layout.log)
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.machinedancing.create_armature()
arm = bpy.context.scene.machinedancing.target
report["armature_bones"] = len(arm.data.bones) if arm else 0
main = getattr(bpy.types, "VIEW3D_PT_machinedancing", None)
if main is not None:
    layout = RecordingLayout()
    main.draw(SimpleNamespace(layout=layout), bpy.context)
    report["generate_button"] = [c.get("text") for c in layout.calls("operator")][:1]
result = bpy.ops.extensions.package_uninstall(repo_index=list(bpy.context.preferences.extensions.repos).index(user_repo),
                                              pkg_id="machinedancing")
report["uninstall"] = sorted(result)
report["after_uninstall_panel"] = hasattr(bpy.types, "VIEW3D_PT_machinedancing")
try:
    bpy.ops.machinedancing.create_armature.get_rna_type()
    report["after_uninstall_operator"] = True
except KeyError:
    report["after_uninstall_operator"] = False
report["after_uninstall_files"] = os.path.exists(os.path.join(user_repo.directory, "machinedancing"))
print("REPORT " + json.dumps(report))
''' % {"operators": OPERATORS, "panels": PANELS}


def blender_ext_tool() -> Path:
    """This bpy's copy of Blender's extension command line tool."""
    scripts = Path(bpy.utils.system_resource("SCRIPTS"))
    tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    assert tool.is_file(), f"no {tool}"
    return tool


def run_tool(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(blender_ext_tool()), *map(str, args)], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def package_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("ext")
    proc = run_tool("build", "--source-dir", PACKAGE, "--output-dir", out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    zips = list(out.glob("machinedancing-*.zip"))
    assert len(zips) == 1, proc.stdout
    return zips[0]


def test_the_built_package_validates_and_holds_the_sources(package_zip):
    proc = run_tool("validate", package_zip)
    assert proc.returncode == 0 and "error" not in (proc.stdout + proc.stderr).lower(), proc.stdout + proc.stderr
    names = set(zipfile.ZipFile(package_zip).namelist())
    assert {"blender_manifest.toml", "__init__.py", "blender/__init__.py", "blender/panel.py",
            "blender/preview.py", "core/__init__.py"} <= names
    sources = {p.relative_to(PACKAGE).as_posix() for p in Path(PACKAGE).rglob("*.py") if "__pycache__" not in p.parts}
    assert {"core/motion/vmd.py", "core/cli/dispatch.py"} <= sources and sources <= names, sources - names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def test_the_extension_installs_enables_draws_and_uninstalls(package_zip, tmp_path):
    user = tmp_path / "blender-user"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user),
               NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba")))
    env.pop("PYTHONPATH", None)
    script = tmp_path / "install.py"
    script.write_text(INSTALL_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(package_zip), str(ROOT / "addon"), str(HERE)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("REPORT ")]
    assert proc.returncode == 0 and lines, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads(lines[-1][len("REPORT "):])

    assert report["install"] == ["FINISHED"]
    assert "bl_ext.user_default.machinedancing" in report["addons"]
    installed = Path(report["module_file"]).resolve()
    assert installed.is_relative_to(user.resolve()), installed      # the installed copy, not the checkout
    assert report["checkout_imported"] == []
    assert all(report["operators"].values()), report["operators"]
    for name in PANELS:
        assert isinstance(report["panels"][name], int) and report["panels"][name] > 0, (name, report["panels"])
    assert report["armature_bones"] >= 20
    assert report["generate_button"] == ["Generate dance"]
    assert report["uninstall"] == ["FINISHED"]
    assert report["after_uninstall_panel"] is False and report["after_uninstall_operator"] is False
    assert report["after_uninstall_files"] is False
