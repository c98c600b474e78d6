# SPDX-License-Identifier: GPL-3.0-or-later
"""mmd_tools (the peer add-on, in ../shared/tools) for side-by-side benchmarks and tests.

Never bundled: :func:`load` puts ``../shared/tools`` on ``sys.path``, imports ``mmd_tools``
and registers it, or returns None with the reason (no ../shared, or a package it needs,
``opencc-python-reimplemented``, missing).  :func:`standard_model_pmx` writes the standard
skeleton as a PMX model (our standard armature, whose leg and toe IK are Blender IK
constraints, converted and exported by mmd_tools), and :func:`import_model` imports such a
file as mmd_tools does a user's model (armature with IK constraints, mesh, morphs).
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def tools_dir() -> Path | None:
    """``../shared/tools`` beside the checkout (or $MACHINEDANCING_SHARED_TOOLS), if present."""
    env = os.environ.get("MACHINEDANCING_SHARED_TOOLS")
    path = Path(env) if env else ROOT.parent / "shared" / "tools"
    return path if (path / "mmd_tools" / "__init__.py").is_file() else None


def load():
    """``(mmd_tools module, None)`` registered in this bpy, or ``(None, reason)``."""
    import bpy

    folder = tools_dir()
    if folder is None:
        return None, "mmd_tools not found (../shared/tools is absent)"
    if bpy.app.version < (4, 4, 0):
        return None, "mmd_tools is run on Blender 4.4+ only (registered in the bpy 4.2 module it crashes it at exit)"
    try:
        import opencc  # noqa: F401  (mmd_tools imports it at registration)
    except ImportError:
        return None, "mmd_tools needs opencc-python-reimplemented==0.1.7 (pip install it into the environment)"
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    import mmd_tools

    if not _registered():
        with quiet():
            mmd_tools.register()
        _registered_here.append(mmd_tools)
    return mmd_tools, None


#: mmd_tools when this module registered it (bpy 4.2 crashes at exit with add-on classes still
#: registered: call :func:`unload` when done).
_registered_here: list = []


def unload() -> None:
    """Unregister mmd_tools if :func:`load` registered it."""
    while _registered_here:
        module = _registered_here.pop()
        with quiet(), contextlib.suppress(Exception):
            module.unregister()


@contextlib.contextmanager
def quiet():
    """mmd_tools logs every step (INFO, DEBUG) and prints: silenced while it works."""
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        logging.disable(previous)


def _registered() -> bool:
    import bpy

    return "MMD_TOOLS_OT_import_vmd" in dir(bpy.types) or hasattr(bpy.types, "MMD_TOOLS_OT_import_vmd")


def standard_model_pmx(path: Path) -> Path:
    """Write the standard skeleton (with leg and toe IK) as a PMX through mmd_tools; returns ``path``.

    Leaves an empty factory scene.
    """
    import bpy

    from machinedancing.blender.armature import create_standard_armature

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = create_standard_armature(with_mannequin=True)      # (its leg IK constraints become the PMX's IK)
    make_active(obj)
    with quiet():
        bpy.ops.mmd_tools.convert_to_mmd_model()
        # export's scale multiplies Blender's metres: 12.5 writes MMD units (import divides by 12.5 again)
        bpy.ops.mmd_tools.export_pmx(filepath=str(path), scale=1.0 / 0.08)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return path


def import_model(pmx: Path):
    """Import a PMX as mmd_tools does (armature, mesh, morphs; IK as constraints); returns the
    armature object, active and selected."""
    import bpy

    with quiet():
        bpy.ops.mmd_tools.import_model(filepath=str(pmx), scale=0.08, types={"MESH", "ARMATURE", "MORPHS"})
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    make_active(arm)
    return arm


def make_active(obj) -> None:
    import bpy

    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)


def import_vmd(path: Path) -> None:
    """mmd_tools' VMD import onto the active armature (scale 0.08, as its users import)."""
    import bpy

    with quiet():
        bpy.ops.mmd_tools.import_vmd(filepath=str(path), scale=0.08)
