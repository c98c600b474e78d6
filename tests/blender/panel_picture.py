# SPDX-License-Identifier: GPL-3.0-or-later
"""A picture of the MachineDancing sidebar, drawn from the layout its panels' draw() recorded.

Background Blender draws no regions, so there is no screenshot to take.  Instead each
panel's ``draw()`` runs on :class:`PictureLayout` (the RNA-checked
:class:`layout_recorder.RecordingLayout`, which also logs the attributes set on each
layout -- ``scale_y``, ``enabled``, ``alert``... -- and every property's RNA and value
at draw time), and :func:`render_panels` lays that log out the way Blender's UILayout
does, roughly (rows share their width, columns stack, boxes pad, aligned blocks join)
and paints it with Pillow in dark-theme colours.  It is a mock-up drawn by us: widget
metrics and colours are approximations of Blender's default theme, icons are simple
stand-ins, and text the font cannot show (Japanese bone names: no CJK font is
installed) is shown by the standard skeleton's English alias.

Typical use (inside a test, with the add-on registered)::

    panels = record_panels(bpy.context, panel_classes)
    picture = render_panels(panels, tmp_path / "panel.png")
    picture.widgets   # what was drawn where (image pixels), for assertions
"""
from __future__ import annotations

import re
import subprocess
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import bpy

from layout_recorder import RecordingLayout

# --------------------------------------------------------------------------- recording


def _rna_info(data, prop: str) -> dict:
    """What drawing a property needs from its RNA definition (a plain snapshot)."""
    rna = data.bl_rna.properties[prop]
    info = dict(type=rna.type, name=rna.name, subtype=rna.subtype)
    if rna.type in ("INT", "FLOAT"):
        info.update(hard_min=rna.hard_min, hard_max=rna.hard_max, soft_min=rna.soft_min, soft_max=rna.soft_max,
                    precision=getattr(rna, "precision", 0), array_length=rna.array_length)
    if rna.type == "ENUM":
        info["items"] = [(item.identifier, item.name) for item in rna.enum_items]
    return info


def _value(data, prop: str):
    """The property's current value as something printable (pointers by name)."""
    value = getattr(data, prop)
    if isinstance(value, bpy.types.ID):
        return value.name
    return value


class PictureLayout(RecordingLayout):
    """A :class:`RecordingLayout` that also logs what a picture needs.

    Extra log entries: ``(depth, "set", {"attribute": name, "value": value})`` when a
    layout attribute is assigned (validated against UILayout's RNA first).  ``prop``
    and ``prop_search`` entries gain ``value`` (read at draw time from the real RNA
    property) and ``rna`` (its type, name, subtype, range, enum items); ``operator``
    entries gain ``label`` (the operator's own label, shown when no text is given).
    """

    def __setattr__(self, name, value):
        super().__setattr__(name, value)
        self.log.append((self.depth, "set", {"attribute": name, "value": value}))

    def __getattr__(self, name):
        make = super().__getattr__(name)   # raises for anything but a container

        def container(**kwargs):
            make(**kwargs)                  # checks the call and logs it
            return PictureLayout(self.log, self.depth + 1)
        return container

    def prop(self, data, prop, **kwargs):
        super().prop(data, prop, **kwargs)
        self.log[-1][2].update(value=_value(data, prop), rna=_rna_info(data, prop))

    def prop_search(self, data, prop, search_data, search_prop, **kwargs):
        super().prop_search(data, prop, search_data, search_prop, **kwargs)
        self.log[-1][2].update(value=_value(data, prop), rna=_rna_info(data, prop))

    def operator(self, idname, **kwargs):
        props = super().operator(idname, **kwargs)
        module, _, name = idname.partition(".")
        self.log[-1][2]["label"] = getattr(getattr(bpy.ops, module), name).get_rna_type().name
        return props


@dataclass
class PanelRecord:
    """One panel's header and the log of its ``draw()``."""

    idname: str
    label: str
    log: list
    parent: str | None = None


def record_panels(context, panel_classes) -> list[PanelRecord]:
    """Run each panel's ``poll`` and ``draw`` on a :class:`PictureLayout`, in the order given.

    Panels whose ``poll`` fails are left out, as Blender would hide them.
    """
    records = []
    for cls in panel_classes:
        if hasattr(cls, "poll") and not cls.poll(context):
            continue
        layout = PictureLayout()
        cls.draw(SimpleNamespace(layout=layout), context)
        records.append(PanelRecord(cls.bl_idname, cls.bl_label, layout.log, getattr(cls, "bl_parent_id", None)))
    return records


# --------------------------------------------------------------------------- the layout tree

_CONTAINERS = ("row", "column", "box", "split", "column_flow", "grid_flow")
#: Layout attributes a sub-layout or item takes from the layout it is made in.
_INHERITED = ("enabled", "active", "alert", "scale_x", "scale_y", "emboss", "use_property_split")


@dataclass
class Node:
    kind: str
    kwargs: dict
    attrs: dict                      # attributes in force when the node was made
    children: list = field(default_factory=list)
    current: dict = field(default_factory=dict)   # (containers) attributes now in force


def build_tree(log: list) -> Node:
    """The layout tree of a recorded log: each entry belongs to the last container one level up."""
    root = Node("column", {}, {})
    stack = [root]
    for depth, kind, kwargs in log:
        parent = stack[depth]
        if kind == "set":
            parent.current[kwargs["attribute"]] = kwargs["value"]
            continue
        inherited = {k: v for k, v in parent.current.items() if k in _INHERITED}
        node = Node(kind, kwargs, inherited)
        parent.children.append(node)
        if kind in _CONTAINERS:
            node.current = dict(inherited)
            del stack[depth + 1:]
            stack.append(node)
    return root


# --------------------------------------------------------------------------- look

UNIT = 20            # Blender's UI_UNIT_Y at scale 1: one widget line
SPACE_Y = 3          # between the items of a column that is not aligned
SPACE_X = 4          # between the items of a row that is not aligned
BOX_PAD = 5
RADIUS = 4
LABEL_SHARE = 0.4    # a property with a label beside its field gives the label this share
REGION_W = 300       # sidebar width (scale 1)
TAB_W = 22
PANEL_MARGIN = 5
CONTENT_INSET = 8
HEADER_H = 26
SUB_HEADER_H = 24
FONT_PX = 11

REGION = (35, 35, 35)
TABS = (27, 27, 27)
PANEL_HEADER = (58, 58, 58)
PANEL_BODY = (47, 47, 47)
SUB_HEADER = (53, 53, 53)
SEPARATOR = (34, 34, 34)
BOX_INNER = (39, 39, 39)
BOX_OUTLINE = (30, 30, 30)
OUTLINE = (30, 30, 30)
TOOL = (84, 84, 84)          # operator buttons, enum segments, check boxes, slider backs
FIELD = (29, 29, 29)         # text, number, pointer and search fields
SELECTED = (71, 114, 179)    # chosen enum item, ticked box, slider fill
ALERT = (171, 62, 62)
TEXT = (230, 230, 230)
TEXT_SELECTED = (255, 255, 255)
TEXT_DIM = (150, 150, 150)
TEXT_ALERT = (255, 120, 110)
ICON_COLOR = (205, 205, 205)
ICON_COLORS = {"ERROR": (235, 170, 60), "REC": (225, 75, 75), "CHECKMARK": (120, 200, 120),
               "INFO": (150, 190, 240), "PLAY": (235, 235, 235)}


def find_font(bold: bool = False) -> str | None:
    """A sans-serif TrueType font on this machine (DejaVu Sans first), or None."""
    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    for folder in ("/usr/share/fonts/truetype/dejavu", "/usr/share/fonts/dejavu", "/usr/share/fonts/TTF"):
        if (Path(folder) / name).is_file():
            return str(Path(folder) / name)
    try:
        out = subprocess.run(["fc-match", "-f", "%{file}", "sans-serif:bold" if bold else "sans-serif"],
                             capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out if out.lower().endswith((".ttf", ".otf")) and Path(out).is_file() else None


# --------------------------------------------------------------------------- text the font can show

def _wide(ch: str) -> bool:
    """CJK, kana, full-width forms: not in DejaVu Sans."""
    return unicodedata.east_asian_width(ch) in ("W", "F")


def _english_names() -> dict[str, str]:
    from machinedancing.core.motion.skeleton import STANDARD

    return dict(zip(STANDARD.names, STANDARD.names_en))


def displayable(text: str, english: dict[str, str]) -> tuple[str, bool]:
    """``text`` with each Japanese bone name replaced by its English alias.

    ``"左ひじ (elbow.L)"`` becomes ``"elbow.L"``, ``"Required: 左ひじ"`` becomes
    ``"Required: elbow.L"``; any other wide character is shown as ``?``.
    Returns (text to draw, whether anything was replaced).
    """
    if not any(_wide(c) for c in text):
        return text, False
    for jp in sorted(english, key=len, reverse=True):
        text = text.replace(jp, english[jp])
    text = re.sub(r"^(.+) \(\1\)$", r"\1", text)
    return "".join("?" if _wide(c) else c for c in text), True


# --------------------------------------------------------------------------- painting

@dataclass
class Widget:
    """A drawn widget with a background: where it is (image pixels) and what it shows."""

    kind: str            # "operator", "number", "slider", "checkbox", "enum", "text", "pointer", "search", "menu"
    text: str
    box: tuple[int, int, int, int]     # x0, y0, x1, y1 (exclusive ends)
    edge_color: tuple[int, int, int]   # the colour just inside its left edge, half-way down
    source: dict                       # the log entry's keyword arguments
    alpha: float = 1.0                 # below 1: painted see-through (a disabled layout)


@dataclass
class Picture:
    path: Path
    size: tuple[int, int]
    widgets: list[Widget]
    panels: list[tuple[str, tuple[int, int, int, int]]]   # (panel label, header box in image pixels)
    caption: list[str]
    replaced_text: bool


class _Painter:
    """Collects drawing operations in layout units; :meth:`paint` scales them onto an image."""

    def __init__(self, scale: int):
        self.s = scale
        self.ops: list = []
        self.widgets: list[Widget] = []
        self.replaced = False
        self.english = _english_names()
        from PIL import ImageFont

        size = FONT_PX * scale
        regular, bold = find_font(), find_font(bold=True)
        self.font = ImageFont.truetype(regular, size) if regular else ImageFont.load_default(size)
        self.bold = ImageFont.truetype(bold, size) if bold else self.font
        self.small = ImageFont.truetype(regular, int(size * 0.82)) if regular else ImageFont.load_default(size * 0.82)

    # -- recording
    def rect(self, box, fill, outline=None, radius=RADIUS, corners=(True, True, True, True), alpha=1.0):
        self.ops.append(("rect", box, fill, outline, radius, corners, alpha))
        return len(self.ops) - 1

    def text(self, x, y, w, h, text, *, color=TEXT, align="left", font=None):
        shown, replaced = displayable(text, self.english)
        self.replaced |= replaced
        self.ops.append(("text", (x, y, w, h), shown, color, align, font or self.font))

    def icon(self, name, x, y, color=None):
        """A 16-unit stand-in icon with its top-left at (x, y)."""
        if name and name not in ("NONE", "BLANK1"):
            self.ops.append(("icon", name, (x, y), color or ICON_COLORS.get(name, ICON_COLOR)))

    def widget(self, kind, text, box, edge_color, source, alpha=1.0):
        s = self.s
        x0, y0, x1, y1 = box
        self.widgets.append(Widget(kind, text, (round(x0 * s), round(y0 * s), round(x1 * s), round(y1 * s)),
                                   edge_color, source, alpha))

    def text_width(self, text, font=None) -> float:
        shown, _ = displayable(text, self.english)
        return (font or self.font).getlength(shown) / self.s

    # -- painting
    def paint(self, image):
        from PIL import Image, ImageDraw

        s = self.s
        draw = ImageDraw.Draw(image)
        for op in self.ops:
            if op[0] == "rect":
                _, (x0, y0, x1, y1), fill, outline, radius, corners, alpha = op
                if fill is None:
                    continue
                box = [round(x0 * s), round(y0 * s), round(x1 * s) - 1, round(y1 * s) - 1]
                if alpha < 1.0:
                    layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
                    ImageDraw.Draw(layer).rounded_rectangle(
                        box, radius * s, fill=fill + (int(255 * alpha),),
                        outline=(outline + (int(255 * alpha),)) if outline else None, width=s, corners=corners)
                    image.paste(Image.alpha_composite(image.convert("RGBA"), layer).convert("RGB"))
                    draw = ImageDraw.Draw(image)
                else:
                    draw.rounded_rectangle(box, radius * s, fill=fill, outline=outline, width=s if outline else 0,
                                           corners=corners)
            elif op[0] == "text":
                _, (x, y, w, h), text, color, align, font = op
                text = _fit(text, font, w * s)
                if not text:
                    continue
                cy = (y + h / 2) * s
                if align == "center":
                    draw.text(((x + w / 2) * s, cy), text, fill=color, font=font, anchor="mm")
                elif align == "right":
                    draw.text(((x + w) * s, cy), text, fill=color, font=font, anchor="rm")
                else:
                    draw.text((x * s, cy), text, fill=color, font=font, anchor="lm")
            elif op[0] == "check":   # the tick inside a 14-unit check box at (x, y)
                _, (x, y), color = op
                draw.line([((x + u) * s, (y + v) * s) for u, v in ((3.5, 7.5), (6.0, 10.0), (10.5, 4.0))],
                          fill=color, width=2 * s, joint="curve")
            elif op[0] == "icon":
                _, name, (x, y), color = op
                _draw_icon(draw, name, x * s, y * s, 16 * s, color, s)


def _fit(text: str, font, width_px: float) -> str:
    """Text clipped with an ellipsis to fit ``width_px`` (as Blender clips labels)."""
    if font.getlength(text) <= width_px:
        return text
    while text and font.getlength(text + "…") > width_px:
        text = text[:-1]
    return text.rstrip() + "…" if text else ""


def _draw_icon(draw, name: str, x: float, y: float, size: float, color, s: int) -> None:
    """Simple geometric stand-ins for Blender's icons (not Blender's artwork)."""
    def p(u, v):
        return (x + u * size, y + v * size)

    w = max(1, s + s // 2)
    if name == "PLAY":
        draw.polygon([p(.28, .2), p(.28, .8), p(.8, .5)], fill=color)
    elif name == "INFO":
        draw.ellipse([p(.15, .15), p(.85, .85)], outline=color, width=w)
        draw.line([p(.5, .45), p(.5, .7)], fill=color, width=w)
        draw.ellipse([p(.46, .27), p(.54, .35)], fill=color)
    elif name == "ERROR":
        draw.polygon([p(.5, .12), p(.9, .85), p(.1, .85)], fill=color)
        draw.line([p(.5, .38), p(.5, .62)], fill=(40, 40, 40), width=w)
        draw.ellipse([p(.46, .69), p(.54, .77)], fill=(40, 40, 40))
    elif name == "CHECKMARK":
        draw.line([p(.18, .52), p(.42, .75), p(.85, .25)], fill=color, width=w + s // 2, joint="curve")
    elif name in ("ARMATURE_DATA", "OUTLINER_OB_ARMATURE"):
        draw.line([p(.25, .78), p(.72, .25)], fill=color, width=w + s)
        for u, v in ((.25, .78), (.72, .25)):
            draw.ellipse([p(u - .13, v - .13), p(u + .13, v + .13)], fill=color)
    elif name == "SOUND":
        draw.polygon([p(.15, .38), p(.35, .38), p(.58, .18), p(.58, .82), p(.35, .62), p(.15, .62)], fill=color)
        draw.arc([p(.5, .28), p(.85, .72)], -60, 60, fill=color, width=w)
    elif name in ("MARKER_HLT", "MARKER"):
        draw.polygon([p(.25, .2), p(.75, .2), p(.75, .55), p(.5, .85), p(.25, .55)], fill=color)
    elif name == "REC":
        draw.ellipse([p(.22, .22), p(.78, .78)], fill=color)
    elif name in ("OUTLINER_DATA_GP_LAYER", "MODIFIER", "NETWORK_DRIVE"):
        for k in range(3):
            draw.rounded_rectangle([p(.15, .16 + .25 * k), p(.85, .34 + .25 * k)], radius=s, fill=color)
    elif name == "KEYINGSET":
        draw.polygon([p(.5, .15), p(.85, .5), p(.5, .85), p(.15, .5)], outline=color, width=w)
        draw.polygon([p(.5, .35), p(.65, .5), p(.5, .65), p(.35, .5)], fill=color)
    elif name in ("GREASEPENCIL", "EDITMODE_HLT"):
        draw.line([p(.22, .78), p(.78, .22)], fill=color, width=w + s)
        draw.polygon([p(.14, .86), p(.18, .68), p(.32, .82)], fill=color)
    elif name == "FILE_REFRESH":
        draw.arc([p(.18, .18), p(.82, .82)], 30, 320, fill=color, width=w)
        draw.polygon([p(.72, .12), p(.9, .38), p(.62, .4)], fill=color)
    elif name in ("IMPORT", "EXPORT"):
        head = [p(.3, .5), p(.7, .5), p(.5, .72)] if name == "IMPORT" else [p(.3, .34), p(.7, .34), p(.5, .12)]
        draw.line([p(.5, .15), p(.5, .62)], fill=color, width=w)
        draw.polygon(head, fill=color)
        draw.line([p(.15, .85), p(.85, .85)], fill=color, width=w)
    elif name in ("FILE_FOLDER", "FILEBROWSER", "FILE"):
        draw.polygon([p(.1, .25), p(.4, .25), p(.48, .35), p(.9, .35), p(.9, .8), p(.1, .8)], outline=color, width=w)
    elif name in ("OBJECT_DATA", "OUTLINER_OB_EMPTY"):
        draw.polygon([p(.5, .12), p(.85, .32), p(.85, .7), p(.5, .9), p(.15, .7), p(.15, .32)], outline=color, width=w)
    elif name in ("SEQUENCE", "SEQ_SEQUENCER", "VIEWZOOM"):
        draw.ellipse([p(.15, .15), p(.62, .62)], outline=color, width=w)
        draw.line([p(.58, .58), p(.85, .85)], fill=color, width=w + s // 2)
    else:   # anything else: a small rounded square
        draw.rounded_rectangle([p(.22, .22), p(.78, .78)], radius=2 * s, outline=color, width=w)


# --------------------------------------------------------------------------- laying out

def _alpha(attrs) -> float:
    return 0.45 if attrs.get("enabled", True) is False else 1.0


def _text_color(attrs, base=TEXT):
    if attrs.get("alert"):
        return TEXT_ALERT
    if attrs.get("enabled", True) is False or attrs.get("active", True) is False:
        return TEXT_DIM
    return base


def _height(node: Node) -> float:
    return UNIT * float(node.attrs.get("scale_y", 1.0))


def _corners(corners, index: int, count: int, horizontal: bool):
    """Round only the outer corners of a joined (aligned) block: (top-left, top-right, bottom-right, bottom-left)."""
    tl, tr, br, bl = corners
    first, last = index == 0, index == count - 1
    if horizontal:
        return (tl and first, tr and last, br and last, bl and first)
    return (tl and first, tr and first, br and last, bl and last)


class _Layout:
    def __init__(self, painter: _Painter):
        self.p = painter

    # -- containers
    def stack(self, children, x, y, w, align=False, corners=(True,) * 4) -> float:
        cy = y
        for i, child in enumerate(children):
            if i:
                cy += 0 if align else SPACE_Y
            c = _corners(corners, i, len(children), horizontal=False) if align else corners
            cy += self.item(child, x, cy, w, c, joined=align)
        return cy - y

    def row(self, children, x, y, w, align=False, corners=(True,) * 4, widths=None) -> float:
        if not children:
            return 0.0
        space = 0 if align else SPACE_X
        n = len(children)
        widths = widths or [(w - space * (n - 1)) / n] * n
        cx, h = x, 0.0
        for i, child in enumerate(children):
            c = _corners(corners, i, n, horizontal=True) if align else corners
            h = max(h, self.item(child, cx, y, widths[i], c, joined=align))
            cx += widths[i] + space
        return h

    def item(self, node: Node, x, y, w, corners=(True,) * 4, joined=False) -> float:
        kind, kw = node.kind, node.kwargs
        align = bool(kw.get("align", False))
        if kind in ("column", "column_flow", "grid_flow"):
            return self.stack(node.children, x, y, w, align, corners)
        if kind == "row":
            return self.row(node.children, x, y, w, align, corners)
        if kind == "split":
            n = len(node.children)
            space = 0 if align else SPACE_X
            factor = float(kw.get("factor", 0.0) or 0.0)
            if n >= 2 and factor > 0.0:
                first = (w - space * (n - 1)) * factor
                rest = (w - space * (n - 1) - first) / (n - 1)
                return self.row(node.children, x, y, w, align, corners, [first] + [rest] * (n - 1))
            return self.row(node.children, x, y, w, align, corners)
        if kind == "box":
            index = self.p.rect((x, y, x + w, y), BOX_INNER, BOX_OUTLINE, radius=RADIUS + 1)
            h = self.stack(node.children, x + BOX_PAD, y + BOX_PAD, w - 2 * BOX_PAD, align) + 2 * BOX_PAD
            op = list(self.p.ops[index])
            op[1] = (x, y, x + w, y + h)
            self.p.ops[index] = tuple(op)
            return h
        if kind == "label":
            return self.label(node, x, y, w)
        if kind == "operator":
            return self.operator(node, x, y, w, corners)
        if kind in ("prop", "prop_search"):
            return self.prop(node, x, y, w, corners)
        raise ValueError(f"cannot draw a recorded {kind!r}")

    # -- items
    def label(self, node, x, y, w, text=None) -> float:
        h = _height(node)
        icon = node.kwargs.get("icon")
        text = node.kwargs.get("text", "") if text is None else text
        tx = x + 2
        if icon and icon != "NONE":
            self.p.icon(icon, x + 1, y + (h - 16) / 2)
            tx = x + 20
        self.p.text(tx, y, x + w - tx, h, text, color=_text_color(node.attrs))
        return h

    def _button(self, kind, node, box, fill, corners, text, icon=None, text_color=None, align="center",
                edge_color=None):
        x0, y0, x1, y1 = box
        attrs = node.attrs
        if attrs.get("alert") and fill in (TOOL, FIELD):
            fill = ALERT
        emboss = attrs.get("emboss", True) and node.kwargs.get("emboss", True)
        if emboss is not False:
            self.p.rect(box, fill, OUTLINE, corners=corners, alpha=_alpha(attrs))
        color = _text_color(attrs, text_color or TEXT)
        w = x1 - x0
        if align == "center":
            tw = self.p.text_width(text) if text else 0
            iw = 20 if icon and icon not in ("NONE",) else 0
            start = x0 + max(4, (w - tw - iw) / 2)
            if iw:
                self.p.icon(icon, start, y0 + (y1 - y0 - 16) / 2)
            self.p.text(start + iw, y0, x1 - 4 - (start + iw), y1 - y0, text, color=color)
        else:
            tx = x0 + 6
            if icon and icon != "NONE":
                self.p.icon(icon, x0 + 3, y0 + (y1 - y0 - 16) / 2)
                tx = x0 + 22
            self.p.text(tx, y0, x1 - 6 - tx, y1 - y0, text, color=color)
        self.p.widget(kind, text, box, edge_color or (fill if emboss is not False else None), node.kwargs,
                      _alpha(attrs))

    def operator(self, node, x, y, w, corners) -> float:
        h = _height(node)
        kw = node.kwargs
        text = kw.get("text", kw.get("label", kw["idname"]))
        fill = SELECTED if kw.get("depress") else TOOL
        self._button("operator", node, (x, y, x + w, y + h), fill, corners, text, icon=kw.get("icon"))
        return h

    def prop(self, node, x, y, w, corners) -> float:
        kw, info = node.kwargs, node.kwargs["rna"]
        h = _height(node)
        value, kind = kw["value"], info["type"]
        name = kw.get("text", info["name"])
        icon = kw.get("icon")
        if node.kind == "prop_search":
            x, w = self._side_label(node, x, y, w, name)
            self._button("search", node, (x, y, x + w, y + h), FIELD, corners, str(value), icon=icon or "VIEWZOOM",
                         align="left")
            return h
        if kind == "BOOLEAN":
            side = 14
            by = y + (h - side) / 2
            fill = SELECTED if value else TOOL
            self.p.rect((x + 2, by, x + 2 + side, by + side), fill, OUTLINE, radius=3, alpha=_alpha(node.attrs))
            if value:
                self.p.ops.append(("check", (x + 2, by), TEXT_SELECTED))
            self.p.widget("checkbox", name, (x + 2, by, x + 2 + side, by + side), fill, kw, _alpha(node.attrs))
            self.p.text(x + 2 + side + 6, y, w - side - 8, h, name, color=_text_color(node.attrs))
            return h
        if kind == "ENUM" and kw.get("expand"):
            items = info["items"]
            n = len(items)
            for i, (ident, label) in enumerate(items):
                x0 = x + w * i / n
                chosen = ident == value
                self._button("enum", node, (x0, y, x + w * (i + 1) / n, y + h), SELECTED if chosen else TOOL,
                             _corners(corners, i, n, horizontal=True), label,
                             text_color=TEXT_SELECTED if chosen else TEXT)
            return h
        if kind == "ENUM":
            label = dict(info["items"]).get(value, str(value))
            x, w = self._side_label(node, x, y, w, name)
            self._button("menu", node, (x, y, x + w, y + h), TOOL, corners, label + "  ▾", icon=icon, align="left")
            return h
        if kind in ("INT", "FLOAT"):
            return self._number(node, x, y, w, h, corners, name, value, info)
        if kind == "POINTER":
            x, w = self._side_label(node, x, y, w, name)
            self._button("pointer", node, (x, y, x + w, y + h), FIELD, corners, str(value or ""),
                         icon=icon or "OBJECT_DATA", align="left")
            return h
        # strings (file paths get the file browser button beside the field)
        x, w = self._side_label(node, x, y, w, name)
        if info["subtype"] in ("FILE_PATH", "DIR_PATH"):
            self._button("text", node, (x, y, x + w - UNIT, y + h), FIELD,
                         (corners[0], False, False, corners[3]), str(value), align="left")
            self._button("operator", node, (x + w - UNIT, y, x + w, y + h), TOOL,
                         (False, corners[1], corners[2], False), "", icon="FILE_FOLDER")
        else:
            self._button("text", node, (x, y, x + w, y + h), FIELD, corners, str(value), align="left")
        return h

    def _side_label(self, node, x, y, w, name):
        """A label left of the field when the property shows its name; the field's (x, w)."""
        if not name:
            return x, w
        lw = w * LABEL_SHARE
        self.p.text(x + 2, y, lw - 6, _height(node), name + ":", color=_text_color(node.attrs))
        return x + lw, w - lw

    def _number(self, node, x, y, w, h, corners, name, value, info) -> float:
        if info["type"] == "FLOAT":
            shown = f"{value:.{max(0, info['precision'])}f}"
            if info["subtype"] == "PERCENTAGE":
                shown += " %"
        else:
            shown = str(value)
        slider = node.kwargs.get("slider") or info["subtype"] == "FACTOR"
        box = (x, y, x + w, y + h)
        fraction = 0.0
        if slider:
            lo, hi = info["soft_min"], info["soft_max"]
            fraction = min(1.0, max(0.0, (value - lo) / (hi - lo))) if hi > lo else 0.0
        back = TOOL if slider else FIELD
        if node.attrs.get("alert"):
            back = ALERT
        self.p.rect(box, back, OUTLINE, corners=corners, alpha=_alpha(node.attrs))
        edge = back
        if slider and fraction > 0.0:
            self.p.rect((x, y, x + max(2 * RADIUS, w * fraction), y + h), SELECTED, None,
                        corners=(corners[0], fraction >= 0.99 and corners[1], fraction >= 0.99 and corners[2],
                                 corners[3]), alpha=_alpha(node.attrs))
            edge = SELECTED
        color = _text_color(node.attrs)
        if name:
            self.p.text(x + 7, y, w * 0.62 - 7, h, name, color=color)
            self.p.text(x + w * 0.62, y, w * 0.38 - 7, h, shown, color=color, align="right")
        else:
            self.p.text(x, y, w, h, shown, color=color, align="center")
        self.p.widget("slider" if slider else "number", f"{name} {shown}".strip(), box, edge, node.kwargs,
                      _alpha(node.attrs))
        return h


# --------------------------------------------------------------------------- the sidebar

def default_caption() -> str:
    return ("Mock-up drawn by tests/blender/panel_picture.py from the layout the panels' draw() "
            f"recorded in headless Blender {bpy.app.version_string} (no screenshot: background "
            "Blender draws no UI). Icons are stand-ins.")


def _wrap(text: str, font, width_px: float) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and font.getlength(trial) > width_px:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


def render_panels(panels: list[PanelRecord], path: Path, *, scale: int = 2, caption: str | None = None,
                  tab: str = "MachineDancing") -> Picture:
    """Draw the recorded panels as a sidebar (all panels open) into the PNG ``path``.

    Sub-panels (``parent`` set) are drawn inside their parent panel, after it, in the
    order given.  Returns what was drawn (image pixel boxes) for assertions.
    """
    from PIL import Image, ImageDraw

    painter = _Painter(scale)
    layout = _Layout(painter)
    x0, x1 = PANEL_MARGIN, REGION_W - PANEL_MARGIN
    cx0, cw = x0 + CONTENT_INSET, x1 - x0 - 2 * CONTENT_INSET
    y = PANEL_MARGIN
    headers = []
    panel_rect = None

    def close_panel(bottom):
        op = list(painter.ops[panel_rect])
        op[1] = (op[1][0], op[1][1], op[1][2], bottom)
        painter.ops[panel_rect] = tuple(op)

    for record in panels:
        tree = build_tree(record.log)
        if record.parent is None:
            if panel_rect is not None:
                close_panel(y)
                y += PANEL_MARGIN
            panel_rect = painter.rect((x0, y, x1, y), PANEL_BODY, None, radius=RADIUS + 1)
            painter.rect((x0, y, x1, y + HEADER_H), PANEL_HEADER, None, radius=RADIUS + 1,
                         corners=(True, True, False, False))
            header_h, font = HEADER_H, painter.bold
            disclosure_x = x0 + 6
        else:
            painter.rect((x0, y, x1, y + 1), SEPARATOR, None, radius=0)
            painter.rect((x0 + 1, y + 1, x1 - 1, y + SUB_HEADER_H), SUB_HEADER, None, radius=0)
            header_h, font = SUB_HEADER_H, painter.font
            disclosure_x = x0 + 12
        # header: open disclosure triangle, label, drag handle
        painter.ops.append(("text", (disclosure_x, y, 12, header_h), "▾", TEXT, "left", painter.font))
        painter.text(disclosure_x + 14, y, x1 - disclosure_x - 40, header_h, record.label, font=font)
        for i in range(3):
            for j in range(2):
                painter.rect((x1 - 16 + 4 * j, y + header_h / 2 - 5 + 4 * i, x1 - 14 + 4 * j,
                              y + header_h / 2 - 3 + 4 * i), TEXT_DIM, None, radius=0)
        headers.append((record.label, (round(x0 * scale), round(y * scale), round(x1 * scale),
                                       round((y + header_h) * scale))))
        y += header_h + 6
        y += layout.stack(tree.children, cx0, y, cw) + 8
    if panel_rect is not None:
        close_panel(y)
    y += PANEL_MARGIN

    caption = default_caption() if caption is None else caption
    if painter.replaced:
        caption += " Japanese bone names are shown by their English aliases (no CJK font here)."
    lines = _wrap(caption, painter.small, (REGION_W - 2 * PANEL_MARGIN) * scale)
    line_h = FONT_PX * 1.25
    for k, line in enumerate(lines):
        painter.ops.append(("text", (PANEL_MARGIN, y + 2 + k * line_h, REGION_W, line_h), line, TEXT_DIM,
                            "left", painter.small))
    height = y + 2 + len(lines) * line_h + PANEL_MARGIN

    size = (round((REGION_W + TAB_W) * scale), round(height * scale))
    image = Image.new("RGB", size, REGION)
    ImageDraw.Draw(image).rectangle([REGION_W * scale, 0, size[0], size[1]], fill=TABS)
    # the sidebar's tab, its name reading downwards as Blender's do
    tw = int(painter.font.getlength(tab)) + 16 * scale
    label = Image.new("RGB", (tw, (TAB_W - 4) * scale), PANEL_HEADER)
    ImageDraw.Draw(label).text((tw / 2, label.size[1] / 2), tab, fill=TEXT, font=painter.font, anchor="mm")
    image.paste(label.rotate(-90, expand=True), (round((REGION_W + 2) * scale), PANEL_MARGIN * scale))
    painter.paint(image)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path, optimize=True)
    return Picture(path, size, painter.widgets, headers, lines, painter.replaced)
