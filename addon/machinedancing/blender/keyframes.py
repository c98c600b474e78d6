# SPDX-License-Identifier: GPL-3.0-or-later
"""Writing dances as keyframes, in bulk, into a new action (the previous one is kept).

Blender 4.4+ stores F-curves in a channelbag per action slot (5.0 removed
``Action.fcurves``); 4.2 keeps them on the action.  :func:`action_fcurves`
hides the difference.  Keys are written with ``keyframe_points.add`` and
``foreach_set`` (see ``benchmarks/bench_blender.py`` for the gain over
``keyframe_insert``).

A new action never replaces the old one in place: the armature's previous
action gets a fake user and is pushed to a muted NLA track named after it, so
nothing is lost by generating or importing again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import bpy

from .retarget import BoneChannels

#: Blender 4.4 introduced slotted (layered) actions; 5.0 removed the legacy ``Action.fcurves``.
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)

#: Keyframe interpolation name -> the enum value ``foreach_set`` takes.
INTERPOLATION = {k: v.value for k, v in bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items.items()}
_INTERPOLATION = INTERPOLATION
_HANDLE_TYPE = {k: v.value for k, v in
                bpy.types.Keyframe.bl_rna.properties["handle_left_type"].enum_items.items()}


@dataclass
class FCurveKeys:
    """The keys of one F-curve.

    Attributes:
        data_path, index: the animated property (``pose.bones["頭"].rotation_quaternion``, 0).
        group: channel group (the bone name).
        frames: (n,) scene frames, increasing.
        values: (n,) values.
        interpolation: one of 'CONSTANT', 'LINEAR', 'BEZIER' for all keys, or (n,) int enum
            values (:data:`INTERPOLATION`) per key.
        handles_left, handles_right: (n, 2) free bezier handles (frame, value), or None for
            automatic (clamped) handles.
    """

    data_path: str
    index: int
    group: str
    frames: np.ndarray
    values: np.ndarray
    interpolation: object = "LINEAR"
    handles_left: np.ndarray | None = None
    handles_right: np.ndarray | None = None


# --------------------------------------------------------------------------- action API (4.2 / 4.4+)

def new_action(name: str, obj=None):
    """A new action (with a slot for ``obj`` on Blender 4.4+)."""
    action = bpy.data.actions.new(name)
    if SLOTTED_ACTIONS and obj is not None:
        action.slots.new(id_type="OBJECT", name=obj.name)
    return action


def _slot_for(action, obj):
    if not SLOTTED_ACTIONS:
        return None
    ad = obj.animation_data if obj is not None else None
    if ad is not None and ad.action == action and getattr(ad, "action_slot", None) is not None:
        return ad.action_slot
    for slot in action.slots:
        if slot.target_id_type in ("OBJECT", "UNSPECIFIED"):
            return slot
    return action.slots.new(id_type="OBJECT", name=obj.name if obj is not None else "Object")


def action_fcurves(action, obj=None, *, create: bool = False):
    """The F-curve collection of ``action`` for ``obj`` (its slot's channelbag on 4.4+).

    Returns None on 4.4+ when the slot has no channelbag yet and ``create`` is False.
    """
    if not SLOTTED_ACTIONS:
        return action.fcurves
    from bpy_extras import anim_utils
    slot = _slot_for(action, obj)
    if create:
        return anim_utils.action_ensure_channelbag_for_slot(action, slot).fcurves
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return bag.fcurves if bag is not None else None


def _new_fcurve(action, obj, fcurves, data_path: str, index: int, group: str, groups: dict | None = None):
    """A new F-curve in ``group`` (``groups``: name -> channel group, the ones this caller made, so
    that writing many curves looks up nothing twice)."""
    if not SLOTTED_ACTIONS:
        return fcurves.new(data_path, index=index, action_group=group)
    grp = groups.get(group) if groups is not None else None
    if grp is None:
        from bpy_extras import anim_utils
        bag = anim_utils.action_ensure_channelbag_for_slot(action, _slot_for(action, obj))
        grp = bag.groups.get(group) if hasattr(bag.groups, "get") else None
        if grp is None:
            grp = next((g for g in bag.groups if g.name == group), None) or bag.groups.new(group)
        if groups is not None:
            groups[group] = grp
    fc = fcurves.new(data_path, index=index)
    fc.group = grp
    return fc


def assign_action(obj, action, *, keep_previous: bool = True) -> None:
    """Make ``action`` the object's active action; the previous one is kept.

    The previous action gets a fake user and a muted NLA track named after it.
    """
    ad = obj.animation_data or obj.animation_data_create()
    old = ad.action
    if old is not None and old != action and keep_previous:
        old.use_fake_user = True
        old_slot = getattr(ad, "action_slot", None)
        track = ad.nla_tracks.new()
        track.name = old.name
        start = int(np.floor(old.frame_range[0]))
        strip = track.strips.new(old.name, start, old)
        if old_slot is not None and hasattr(strip, "action_slot"):
            try:
                strip.action_slot = old_slot
            except (TypeError, RuntimeError, AttributeError):
                pass
        track.mute = True
    ad.action = action
    if SLOTTED_ACTIONS:
        slot = _slot_for(action, None) if ad.action_slot is None else ad.action_slot
        if ad.action_slot is None and slot is not None:
            ad.action_slot = slot


def write_action(obj, name: str, curves: list[FCurveKeys], *, keep_previous: bool = True):
    """Create a new action holding ``curves`` and assign it to ``obj`` (the previous action is kept).

    Returns:
        The new action.
    """
    action = new_action(name, obj)
    try:
        fcurves = action_fcurves(action, obj, create=True)
        groups: dict = {}
        for c in curves:
            fc = _new_fcurve(action, obj, fcurves, c.data_path, c.index, c.group, groups)
            write_keys(fc, c)
    except BaseException:
        bpy.data.actions.remove(action)
        raise
    assign_action(obj, action, keep_previous=keep_previous)
    return action


def write_keys(fcurve, keys: FCurveKeys) -> None:
    """Fill an empty F-curve with ``keys`` in bulk (``keyframe_points.add`` + ``foreach_set``)."""
    n = len(keys.frames)
    kp = fcurve.keyframe_points
    kp.add(n)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = keys.frames
    co[:, 1] = keys.values
    kp.foreach_set("co", co.ravel())
    # (enums as uint8, the bytes Blender stores them in: foreach_set copies those directly,
    # ten times faster than converting int32 item by item; the same values are written)
    if isinstance(keys.interpolation, str):
        # new points are bezier with automatic handles whatever the preferences say
        # (``ED_keyframes_add``): nothing to write for those
        if keys.interpolation != "BEZIER":
            kp.foreach_set("interpolation", np.full(n, _INTERPOLATION[keys.interpolation], dtype=np.uint8))
    else:
        kp.foreach_set("interpolation", np.asarray(keys.interpolation, dtype=np.uint8))
    if keys.handles_left is not None and keys.handles_right is not None:
        free = np.full(n, _HANDLE_TYPE["FREE"], dtype=np.uint8)
        kp.foreach_set("handle_left_type", free)
        kp.foreach_set("handle_right_type", free)
        kp.foreach_set("handle_left", np.asarray(keys.handles_left, dtype=np.float32).ravel())
        kp.foreach_set("handle_right", np.asarray(keys.handles_right, dtype=np.float32).ravel())
        fcurve.update()
    else:  # new points have automatic clamped handles: update() places them
        fcurve.update()


#: Every stored field of a keyframe point (``bpy.types.Keyframe``, the same in 4.2 and 5.0; ``co_ui``
#: is ``co`` seen by the UI): (name, dtype, width).  Enums as uint8, the bytes Blender keeps them in.
_POINT_FIELDS = (("co", np.float32, 2), ("handle_left", np.float32, 2), ("handle_right", np.float32, 2),
                 ("handle_left_type", np.uint8, 1), ("handle_right_type", np.uint8, 1),
                 ("interpolation", np.uint8, 1), ("type", np.uint8, 1), ("easing", np.uint8, 1),
                 ("back", np.float32, 1), ("amplitude", np.float32, 1), ("period", np.float32, 1),
                 ("select_control_point", bool, 1), ("select_left_handle", bool, 1),
                 ("select_right_handle", bool, 1))


def _read_points(kp) -> dict:
    n = len(kp)
    out = {}
    for name, dtype, width in _POINT_FIELDS:
        a = np.empty(n * width, dtype=dtype)
        kp.foreach_get(name, a)
        out[name] = a.reshape(n, width) if width > 1 else a
    return out


_NEW_POINT: dict = {}


def _new_point_fields(kp) -> dict:
    """{field: (1, …) values} of a point as ``keyframe_points.add`` makes it (the same in every curve
    of a Blender session: read once, from a point added to ``kp`` and removed again)."""
    if not _NEW_POINT:
        kp.add(1)
        fields = _read_points(kp)
        kp.remove(kp[len(kp) - 1], fast=True)
        _NEW_POINT.update({name: values[-1:].copy() for name, values in fields.items()})
    return _NEW_POINT


def replace_keys_between(fcurve, keys: FCurveKeys, lo: float, hi: float) -> None:
    """The points of ``fcurve`` in frames [lo, hi] replaced by ``keys``' points there; every point
    outside keeps every field as it was (its handles too: Blender is not asked to recalculate them).

    The whole curve is rewritten in bulk (``foreach_get`` / ``foreach_set`` of every field, in frame
    order), the collection only grown or shrunk at its end: no per-point insert or remove, and no
    ``update()`` (milliseconds a curve on an armature's action) unless new points need automatic
    handles (``keys`` without handles).  New points get Blender's defaults for the fields ``keys``
    does not give (keyframe type, easing, selection).
    """
    kp = fcurve.keyframe_points
    old = _read_points(kp)
    x = old["co"][:, 0]
    keep = ~((x >= lo - 1e-6) & (x <= hi + 1e-6))
    frames = np.asarray(keys.frames, dtype=float)
    inside = (frames >= lo - 1e-6) & (frames <= hi + 1e-6)
    k, n_kept = int(inside.sum()), int(keep.sum())
    grow = n_kept + k - len(kp)
    if grow > 0:
        kp.add(grow)
    for _ in range(-grow):
        kp.remove(kp[len(kp) - 1], fast=True)
    default = _new_point_fields(kp)
    new = {name: np.repeat(default[name], k, axis=0) for name, _, _ in _POINT_FIELDS}
    new["co"][:, 0] = frames[inside]
    new["co"][:, 1] = np.asarray(keys.values, dtype=float)[inside]
    new["interpolation"][:] = (_INTERPOLATION[keys.interpolation] if isinstance(keys.interpolation, str)
                               else np.asarray(keys.interpolation, dtype=np.uint8)[inside])
    handles = keys.handles_left is not None and keys.handles_right is not None
    if handles:
        new["handle_left_type"][:] = new["handle_right_type"][:] = _HANDLE_TYPE["FREE"]
        new["handle_left"][:] = np.asarray(keys.handles_left, dtype=np.float32)[inside]
        new["handle_right"][:] = np.asarray(keys.handles_right, dtype=np.float32)[inside]
    order = np.argsort(np.concatenate([x[keep], new["co"][:, 0]]), kind="stable")
    merged = {name: np.concatenate([old[name][keep], new[name]])[order] for name, _, _ in _POINT_FIELDS}
    for name, _, _ in _POINT_FIELDS:
        kp.foreach_set(name, merged[name].ravel())
    if not handles:                         # automatic handles for the new points: update() places them,
        fcurve.update()                     # and may move the neighbours': those are put back
        placed = _read_points(kp)
        was_kept = order < n_kept
        for name in ("handle_left", "handle_right", "handle_left_type", "handle_right_type"):
            if not np.array_equal(placed[name][was_kept], merged[name][was_kept]):
                placed[name][was_kept] = merged[name][was_kept]
                kp.foreach_set(name, placed[name].ravel())


# --------------------------------------------------------------------------- bones

def rotation_path(bone: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"].rotation_quaternion'


def location_path(bone: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"].location'


def channel_curves(channels: dict[str, BoneChannels], frames: np.ndarray, *,
                   interpolation: str = "LINEAR") -> list[FCurveKeys]:
    """F-curve keys of bone channels sampled at ``frames (K,)`` (each channel (K, ...)).

    Rotations become ``rotation_quaternion`` W, X, Y, Z (Blender's order), locations X, Y, Z.
    """
    frames = np.asarray(frames, dtype=float)
    curves = []
    for bone, ch in channels.items():
        wxyz = ch.rotation[:, [3, 0, 1, 2]]
        for k in range(4):
            curves.append(FCurveKeys(rotation_path(bone), k, bone, frames, wxyz[:, k], interpolation))
        if ch.location is not None:
            for k in range(3):
                curves.append(FCurveKeys(location_path(bone), k, bone, frames, ch.location[:, k], interpolation))
    return curves


def ik_influence_curves(obj, bones, frame: float, *, skip=frozenset()) -> list[FCurveKeys]:
    """One key of influence 0 on every IK constraint of ``bones`` (so the FK keys drive the legs) but
    those in ``skip`` ({(bone, constraint name)}: the leg IK an IK-keyed action keys on)."""
    out = []
    for name in bones:
        pb = obj.pose.bones.get(name)
        if pb is None:
            continue
        for c in pb.constraints:
            if c.type == "IK" and (name, c.name) not in skip:
                path = (f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
                        f'.constraints["{bpy.utils.escape_identifier(c.name)}"].influence')
                out.append(FCurveKeys(path, 0, name, np.array([frame]), np.array([0.0]), "CONSTANT"))
    return out


def prepare_bones(obj, bones) -> None:
    """Keyed bones rotate by quaternion (call it once the action is written, so that a
    failed write leaves the bones' rotation modes as they were)."""
    for name in bones:
        pb = obj.pose.bones.get(name)
        if pb is not None and pb.rotation_mode != "QUATERNION":
            pb.rotation_mode = "QUATERNION"
