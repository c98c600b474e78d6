# SPDX-License-Identifier: GPL-3.0-or-later
"""The Direct operators (ids stable for scripts): a generated action directed bar by bar.

``machinedancing.direct_redo``       new moves for the range's bars (again: the next alternative)
``machinedancing.direct_choose``     vocab: the range's first bar danced with this vocabulary (the
                                     Alternatives menu, ``MACHINEDANCING_MT_direct_alternatives``:
                                     ranked by the model's fit there, each with a thumbnail)
``machinedancing.direct_lock``       lock (True) or unlock (False) the range's bars
``machinedancing.direct_copy``       the range's bars danced again from the bar under the playhead
``machinedancing.direct_mirror``     the range's bars mirrored left to right

The range is the bars of the timeline's preview range when it is on, else the bar under the playhead
(bars numbered as the beat markers name them).  The locked bars' markers are named ``Bar 5 (locked)``
(``markers.mark_locked_bars``) after each.  Each is undoable; keys outside an operation's region
(one bar either side of its bars), hand edits included, stay as they are (``directing``).
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty

from .operator_support import _fail, model_argument, music_source, target_armature

_UNDO = {"REGISTER", "UNDO"}
_MUSIC_CACHE: dict = {}
_CANDIDATE_ITEMS: list = []


def range_frames(context) -> tuple[int, int]:
    """The scene frames of the range: the preview range when on, else the playhead's frame."""
    scene = context.scene
    if scene.use_preview_range:
        return int(scene.frame_preview_start), int(scene.frame_preview_end)
    return int(scene.frame_current), int(scene.frame_current)


def _state(context):
    """(armature, plan, zero frame, (lo, hi) bar indices of the range, model)."""
    from ..core.pipeline import resolve_model
    from . import directing

    obj = target_armature(context)
    _, plan, _, zero = directing.read_direction(obj, motion=False)
    lo, hi = directing.bars_of_frames(plan, zero, *range_frames(context))
    model = resolve_model(model_argument(context))
    plan.check_model(model, where="the action's plan")
    return obj, plan, zero, (lo, hi), model


def _music(context, plan, model):
    """The song's ``core.directing.SongMusic`` (kept while the song and the model stay the same)."""
    from ..core import directing as core_directing
    from ..core.model.dance_plan import file_digest, model_digest

    with music_source(context) as (path, _, _):
        digest = file_digest(path)
        plan.check_song(digest, where="the action's plan")
        key = (digest, model_digest(model), plan.settings["follow_energy"], plan.settings["follow_repeats"])
        if key not in _MUSIC_CACHE:
            _MUSIC_CACHE.clear()
            _MUSIC_CACHE[key] = core_directing.SongMusic.of_file(path, plan, model)
        return _MUSIC_CACHE[key]


class _DirectOperator:
    bl_options = _UNDO

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def new_plan(self, context, plan, lo, hi, model):
        raise NotImplementedError

    def execute(self, context):
        from ..core import directing as core_directing
        from . import directing, markers

        try:
            obj, plan, zero, (lo, hi), model = _state(context)
            new_plan = self.new_plan(context, plan, lo, hi, model)
            done = directing.apply_plan(obj, new_plan, model=model)
            markers.mark_locked_bars(context.scene, directing.locked_bar_frames(new_plan, zero))
        except Exception as exc:
            return _fail(self, exc)
        bars = core_directing.bar_runs_text(done["bars"]) or "none"
        self.report({"INFO"}, f"{obj.name}: {self.bl_label.lower()}; bars changed: {bars}")
        return {"FINISHED"}


class MACHINEDANCING_OT_direct_redo(_DirectOperator, bpy.types.Operator):
    """New moves for the range's bars, the bars around them kept; again: the next alternative"""

    bl_idname = "machinedancing.direct_redo"
    bl_label = "Redo bars"

    def new_plan(self, context, plan, lo, hi, model):
        from ..core import directing as core_directing

        seed = context.scene.machinedancing.seed if plan.settings["variation"] > 0 else None
        return core_directing.redo(plan, _music(context, plan, model), lo, hi, seed=seed)


#: The most alternatives listed, and the thumbnails' size in the Alternatives menu (× an icon's).
MAX_ALTERNATIVES = 24
THUMBNAIL_SCALE = 4.0
ALTERNATIVE_COLUMNS = 6
_RANKED: dict = {}


def ranked_alternatives(context):
    """(bar number, current vocabulary, model, [Candidate], best first) for the range's first bar,
    kept while the action's plan, the range and the model stay the same."""
    from ..core import directing as core_directing
    from . import directing

    obj = target_armature(context)
    action = obj.animation_data.action if obj.animation_data is not None else None
    key = (obj.name, action.get(directing.PLAN_PROPERTY) if action is not None else None, range_frames(context),
           model_argument(context))
    if key not in _RANKED:
        _, plan, _, (lo, _), model = _state(context)
        ranked = core_directing.candidates(plan, _music(context, plan, model), lo)[:MAX_ALTERNATIVES]
        _RANKED.clear()
        _RANKED[key] = (int(plan.numbers()[lo]), int(plan.rendering.vocab[lo]), model, ranked)
    return _RANKED[key]


def _candidate_items(self, context):
    """The Alternatives as enum items: the range's first bar's vocabularies, best first, each with its
    thumbnail (``direct_previews``) as its icon."""
    from . import direct_previews

    _CANDIDATE_ITEMS.clear()
    try:
        _, now, model, ranked = ranked_alternatives(context)
        best = ranked[0].total
        for c in ranked:
            mark = " (now)" if c.vocab == now else ""
            _CANDIDATE_ITEMS.append((str(c.vocab), f"{c.vocab:4d} {c.total - best:+.1f}{mark}",
                                     f"vocabulary {c.vocab}: {c.total - best:+.1f} nats below the best "
                                     f"(music {c.emission:.1f}, from the bar before {c.from_previous:+.1f}, "
                                     f"to the bar after {c.to_next:+.1f})",
                                     direct_previews.move_icon(model, c.vocab), c.vocab))
    except Exception as exc:                     # (the list is empty; choosing reports why)
        _CANDIDATE_ITEMS.append(("-1", "no alternatives", str(exc)))
    return _CANDIDATE_ITEMS


class MACHINEDANCING_OT_direct_choose(_DirectOperator, bpy.types.Operator):
    """Dance the range's first bar with the chosen vocabulary (ranked by the model's fit there)"""

    bl_idname = "machinedancing.direct_choose"
    bl_label = "Choose a move"
    bl_property = "vocab"

    vocab: EnumProperty(name="Move", items=_candidate_items)

    def invoke(self, context, event):
        context.window_manager.invoke_search_popup(self)
        return {"RUNNING_MODAL"}

    def new_plan(self, context, plan, lo, hi, model):
        from ..core import directing as core_directing
        from ..core.errors import UserInputError

        vocab = int(self.vocab)
        if vocab < 0:
            raise UserInputError("no alternatives for this bar: " + _CANDIDATE_ITEMS[0][2])
        return core_directing.set_vocabulary(plan, lo, vocab, model)


class MACHINEDANCING_OT_direct_lock(_DirectOperator, bpy.types.Operator):
    """Lock the range's bars (kept by every later redo), or unlock them"""

    bl_idname = "machinedancing.direct_lock"
    bl_label = "Lock bars"

    lock: BoolProperty(name="Lock", default=True)

    def new_plan(self, context, plan, lo, hi, model):
        from ..core import directing as core_directing

        return core_directing.set_lock(plan, lo, hi, self.lock)


class MACHINEDANCING_OT_direct_copy(_DirectOperator, bpy.types.Operator):
    """Dance the range's bars again from the bar under the playhead"""

    bl_idname = "machinedancing.direct_copy"
    bl_label = "Copy to playhead"

    def new_plan(self, context, plan, lo, hi, model):
        from ..core import directing as core_directing
        from . import directing

        zero = directing.read_direction(target_armature(context), motion=False)[3]
        frame = context.scene.frame_current
        dest, _ = directing.bars_of_frames(plan, zero, frame, frame)
        return core_directing.copy_bars(plan, lo, hi, dest)


class MACHINEDANCING_OT_direct_mirror(_DirectOperator, bpy.types.Operator):
    """Mirror the range's bars left to right"""

    bl_idname = "machinedancing.direct_mirror"
    bl_label = "Mirror bars"

    def new_plan(self, context, plan, lo, hi, model):
        from ..core import directing as core_directing

        return core_directing.mirror_bars(plan, lo, hi)


class MACHINEDANCING_MT_direct_alternatives(bpy.types.Menu):
    """The range's first bar's moves, best first, each a thumbnail of its pose and a button choosing it"""

    bl_idname = "MACHINEDANCING_MT_direct_alternatives"
    bl_label = "Alternatives"

    def draw(self, context):
        draw_alternatives(self.layout, context)


def draw_alternatives(layout, context) -> None:
    """The Alternatives menu: a grid of the candidates' thumbnails (``direct_previews``), each above a
    button that dances it (nats below the best; the current move pressed)."""
    from . import direct_previews

    layout.operator_context = "EXEC_DEFAULT"
    try:
        number, now, model, ranked = ranked_alternatives(context)
    except Exception as exc:
        layout.label(text=f"No alternatives: {exc}", icon="ERROR")
        return
    layout.label(text=f"Moves for bar {number}, best first (nats below the best)")
    grid = layout.grid_flow(row_major=True, columns=ALTERNATIVE_COLUMNS, even_columns=True)
    best = ranked[0].total
    for c in ranked:
        col = grid.column(align=True)
        col.template_icon(icon_value=direct_previews.move_icon(model, c.vocab), scale=THUMBNAIL_SCALE)
        op = col.operator(MACHINEDANCING_OT_direct_choose.bl_idname, text=f"{c.vocab}  {c.total - best:+.1f}",
                          depress=c.vocab == now)
        op.vocab = str(c.vocab)


def draw_direct(layout, context) -> None:
    """The panel's Direct part: the range, the operators, the locked bars."""
    from . import directing

    box = layout.box()
    box.label(text="Direct", icon="SEQ_STRIP_DUPLICATE")
    obj = context.scene.machinedancing.target or context.active_object
    try:
        _, plan, _, zero = (directing.read_direction(obj, motion=False) if obj is not None and obj.type == "ARMATURE"
                            else (None,) * 4)
    except Exception:
        plan = None
    if plan is None:
        box.label(text="Generate a dance (30 fps, reduced keys) to direct it", icon="INFO")
        return
    lo, hi = directing.bars_of_frames(plan, zero, *range_frames(context))
    numbers = plan.numbers()
    where = "preview range" if context.scene.use_preview_range else "playhead"
    box.label(text=f"Bars {numbers[lo]}–{numbers[hi]} ({where})" if hi > lo else f"Bar {numbers[lo]} ({where})")
    row = box.row(align=True)
    row.operator(MACHINEDANCING_OT_direct_redo.bl_idname, text="Redo", icon="FILE_REFRESH")
    row.menu(MACHINEDANCING_MT_direct_alternatives.bl_idname, text="Alternatives", icon="IMAGE_DATA")
    row = box.row(align=True)
    row.operator(MACHINEDANCING_OT_direct_lock.bl_idname, text="Lock", icon="LOCKED").lock = True
    row.operator(MACHINEDANCING_OT_direct_lock.bl_idname, text="Unlock", icon="UNLOCKED").lock = False
    row = box.row(align=True)
    row.operator(MACHINEDANCING_OT_direct_copy.bl_idname, icon="PASTEDOWN")
    row.operator(MACHINEDANCING_OT_direct_mirror.bl_idname, text="Mirror", icon="MOD_MIRROR")
    locked = directing.locked_text(plan)
    box.label(text=f"Locked: {locked}" if locked else "No bar locked", icon="LOCKED" if locked else "UNLOCKED")


classes = (MACHINEDANCING_OT_direct_redo, MACHINEDANCING_OT_direct_choose, MACHINEDANCING_OT_direct_lock,
           MACHINEDANCING_OT_direct_copy, MACHINEDANCING_OT_direct_mirror, MACHINEDANCING_MT_direct_alternatives)
