# SPDX-License-Identifier: GPL-3.0-or-later
"""The Blender side of MachineDancing: everything here imports ``bpy``.

Modules: ``armature`` (standard MMD rig + mannequin), ``retarget`` (bone names,
rest-orientation conversion), ``keyframes`` (bulk keys, actions on 4.2 and
4.4+), ``mmd_fcurves`` (VMD keys as F-curves), ``pose_keyframes`` (a pose sequence as keys),
``vmd_import`` / ``vmd_export``,
``bvh_io`` (BVH import), ``markers`` (beat markers <-> BeatGrid), ``properties``,
``operators`` (with ``operator_support``), ``directing`` + ``direct_operators`` + ``direct_previews`` (the panel's Direct part, its thumbnails),
``panel``, ``preview`` (Workbench previews;
``preview_framing``: meshes and camera, ``preview_media``: MP4 and contact sheet).
"""
from __future__ import annotations

import bpy

from . import direct_operators, direct_previews, operators, panel, properties

_classes = properties.classes + operators.classes + direct_operators.classes + panel.classes
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(_classes)


def register() -> None:
    _register_classes()
    properties.register_properties()
    operators.register_menus()


def unregister() -> None:
    operators.unregister_menus()
    properties.unregister_properties()
    _unregister_classes()
    direct_previews.free()
