# SPDX-License-Identifier: GPL-3.0-or-later
"""A stand-in for ``bpy.types.UILayout`` that checks every call against Blender's own RNA.

Background Blender draws no regions, so a panel's ``draw()`` is run with this
layout: each call must name a real UILayout function with real keyword
arguments (from ``bpy.types.UILayout.bl_rna.functions``), valid icons, existing
properties (``data.bl_rna.properties``) and registered operators, exactly what
Blender's drawing would reject.  Calls are logged for assertions.
"""
from __future__ import annotations

import bpy

_RNA_FUNCS = bpy.types.UILayout.bl_rna.functions
_ICONS = set(_RNA_FUNCS["label"].parameters["icon"].enum_items.keys())
_ATTRIBUTES = set(bpy.types.UILayout.bl_rna.properties.keys())
_CONTAINERS = ("row", "column", "box", "split", "column_flow", "grid_flow")


class OperatorPropsStub:
    """What ``layout.operator()`` returns: accepts only the operator's real properties."""

    def __init__(self, rna):
        object.__setattr__(self, "_rna", rna)

    def __setattr__(self, name, value):
        if name not in self._rna.properties:
            raise AttributeError(f"operator {self._rna.identifier} has no property {name!r}")


class RecordingLayout:
    def __init__(self, log=None, depth=0):
        object.__setattr__(self, "log", [] if log is None else log)
        object.__setattr__(self, "depth", depth)

    def __setattr__(self, name, value):
        if name not in _ATTRIBUTES:
            raise AttributeError(f"UILayout has no attribute {name!r}")

    def _check(self, func: str, kwargs: dict) -> None:
        params = _RNA_FUNCS[func].parameters
        for k in kwargs:
            if k not in params:
                raise TypeError(f"UILayout.{func}() got an unexpected keyword argument {k!r}")
        icon = kwargs.get("icon")
        if icon is not None and icon not in _ICONS:
            raise TypeError(f"UILayout.{func}(): icon {icon!r} not found")

    def __getattr__(self, name):
        if name in _CONTAINERS:
            def container(**kwargs):
                self._check(name, kwargs)
                self.log.append((self.depth, name, kwargs))
                return RecordingLayout(self.log, self.depth + 1)
            return container
        raise AttributeError(f"RecordingLayout does not emulate UILayout.{name}")

    def label(self, **kwargs):
        self._check("label", kwargs)
        self.log.append((self.depth, "label", kwargs))

    def separator(self, **kwargs):
        self._check("separator", kwargs)

    def prop(self, data, prop, **kwargs):
        self._check("prop", kwargs)
        if prop not in data.bl_rna.properties:
            raise TypeError(f"UILayout.prop(): property {prop!r} not found in {data.bl_rna.identifier}")
        self.log.append((self.depth, "prop", dict(kwargs, data=data.bl_rna.identifier, property=prop)))

    def prop_search(self, data, prop, search_data, search_prop, **kwargs):
        self._check("prop_search", kwargs)
        if prop not in data.bl_rna.properties:
            raise TypeError(f"prop_search: property {prop!r} not found in {data.bl_rna.identifier}")
        if search_prop not in search_data.bl_rna.properties:
            raise TypeError(f"prop_search: collection {search_prop!r} not found in "
                            f"{search_data.bl_rna.identifier}")
        getattr(search_data, search_prop)  # must be readable
        self.log.append((self.depth, "prop_search", dict(kwargs, property=prop, search=search_prop)))

    def operator(self, idname, **kwargs):
        self._check("operator", kwargs)
        module, _, name = idname.partition(".")
        op = getattr(getattr(bpy.ops, module), name)
        rna = op.get_rna_type()  # raises KeyError for an unregistered operator
        self.log.append((self.depth, "operator", dict(kwargs, idname=idname)))
        return OperatorPropsStub(rna)

    def operator_menu_enum(self, idname, property, **kwargs):
        self._check("operator_menu_enum", kwargs)
        module, _, name = idname.partition(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        if property not in rna.properties or rna.properties[property].type != "ENUM":
            raise TypeError(f"operator_menu_enum: {idname} has no enum property {property!r}")
        self.log.append((self.depth, "operator", dict(kwargs, idname=idname, property=property)))

    def menu(self, menu, **kwargs):
        self._check("menu", kwargs)
        cls = getattr(bpy.types, menu, None)
        if cls is None or not issubclass(cls, bpy.types.Menu):
            raise TypeError(f"UILayout.menu(): unknown menu type {menu!r}")
        self.log.append((self.depth, "menu", dict(kwargs, menu=menu)))

    def template_icon(self, **kwargs):
        self._check("template_icon", kwargs)
        if not isinstance(kwargs.get("icon_value"), int):
            raise TypeError("UILayout.template_icon(): icon_value must be an int")
        self.log.append((self.depth, "template_icon", kwargs))

    # -- queries for tests
    def calls(self, kind: str) -> list[dict]:
        return [kw for _, k, kw in self.log if k == kind]

    def texts(self) -> list[str]:
        return [kw.get("text", "") for _, k, kw in self.log if k in ("label", "operator")]
