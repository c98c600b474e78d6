# SPDX-License-Identifier: GPL-3.0-or-later
"""Directing a generated action bar by bar in Blender: the plan kept with the action, and an
operation's region keyed anew in the action's F-curves, every F-curve key outside it untouched.

Generate Dance stores on the new action (:func:`store_direction`):

* ``machinedancing_plan``: the plan's JSON (``core.model.dance_plan``);
* ``machinedancing_vmd``: the MMD tracks the action's keys play (``pose_keyframes``' reduced keys, as a
  VMD, zlib + base64), what ``core.directing.splice`` splices into;
* ``machinedancing_zero_frame``: the scene frame of the song's time 0.

An operation (:func:`apply_plan`) splices the new plan's changed bars into those tracks, turns the
tracks of a window around each region into F-curve keys as Generate does (``mmd_fcurves.track_fcurves``,
``leg_ik.target_curves``), and in every F-curve they key replaces the points inside the region (scene
frames zero + first .. zero + last) by those; points outside it, a user's hand edits included, are
not touched.  Blender's undo restores the action and its properties.
"""
from __future__ import annotations

import base64
import json
import zlib

import numpy as np

from ..core.errors import UserInputError
from . import keyframes

PLAN_PROPERTY = "machinedancing_plan"
VMD_PROPERTY = "machinedancing_vmd"
ZERO_PROPERTY = "machinedancing_zero_frame"
#: Frames either side of a region whose keys are turned into F-curve keys with it (their context).
WINDOW_MARGIN = 120
#: zlib level of the tracks kept on the action: 1 compresses a 3-minute dance in a third of level 6's
#: time (0.03 s against 0.09 s for 4 MB of VMD; each Direct operation stores them again), 20 % larger.
TRACKS_COMPRESSION = 1


def store_direction(action, plan, tracks: dict, zero_frame: int, first_frame: int) -> None:
    """Keep ``plan`` and the MMD ``tracks`` ({bone: BoneTrack}, frames 0.. from song frame ``first_frame``)
    on ``action``."""
    from dataclasses import replace as dc_replace

    from ..core.motion.vmd import VmdMotion
    from ..core.motion.vmd_file import serialize_vmd

    shifted = [dc_replace(t, frames=np.asarray(t.frames, dtype=np.int64) + int(first_frame)) for t in tracks.values()]
    data = serialize_vmd(VmdMotion.from_bone_tracks(shifted))
    store_plan_only(action, plan)
    _store_tracks(action, data)
    action[ZERO_PROPERTY] = int(zero_frame)


def _store_tracks(action, vmd_bytes: bytes) -> None:
    action[VMD_PROPERTY] = base64.b64encode(zlib.compress(vmd_bytes, TRACKS_COMPRESSION)).decode("ascii")


def read_direction(obj, *, motion: bool = True):
    """(action, plan, VMD motion of its tracks (None unless ``motion``), zero frame) of ``obj``'s action;
    UserInputError when the action was not generated with a plan."""
    from ..core.model.dance_plan import plan_from_json
    from ..core.motion.vmd_file import parse_vmd

    ad = obj.animation_data
    action = ad.action if ad is not None else None
    if action is None or PLAN_PROPERTY not in action or VMD_PROPERTY not in action:
        raise UserInputError(f"{obj.name}: its action was not made by Generate dance at 30 fps, so it has no "
                             f"plan to direct; generate a dance first")
    plan = plan_from_json(json.loads(action[PLAN_PROPERTY]), f"action {action.name!r}")
    tracks = parse_vmd(zlib.decompress(base64.b64decode(action[VMD_PROPERTY]))) if motion else None
    return action, plan, tracks, int(action[ZERO_PROPERTY])


def bars_of_frames(plan, zero_frame: int, first: float, last: float) -> tuple[int, int]:
    """(lo, hi) bar indices of the plan's bars that scene frames ``first .. last`` lie in."""
    grid = plan.grid()
    p = np.asarray(grid.time_to_position((np.array([first, last], dtype=float) - zero_frame) / 30.0))
    lo = int(np.floor(p[0] + 1e-6)) - int(plan.bars[0])
    hi = int(np.floor(p[1] - 1e-6)) - int(plan.bars[0]) if last > first else lo
    lo, hi = max(lo, 0), min(max(hi, lo), plan.num_bars - 1)
    return lo, hi


def _fcurves_by_path(action, obj) -> dict:
    fcurves = keyframes.action_fcurves(action, obj)
    return {} if fcurves is None else {(fc.data_path, fc.array_index): fc for fc in fcurves}


def _window_tracks(tracks: dict, s0: int, s1: int) -> dict:
    from dataclasses import replace as dc_replace

    out = {}
    for name, t in tracks.items():
        f = np.asarray(t.frames)
        keep = (f >= s0) & (f <= s1)
        if keep.any():
            out[name] = dc_replace(t, frames=f[keep] - s0, locations=t.locations[keep], rotations=t.rotations[keep],
                                   interpolation=t.interpolation[keep])
    return out


def _region_curves(obj, retarget, legs, tracks: dict, s0: int, s1: int, zero_frame: int) -> list:
    """F-curve keys (``keyframes.FCurveKeys``) of the tracks' keys in song frames s0 .. s1."""
    from ..core.motion.dance_keys import playback_pose
    from . import leg_ik, mmd_fcurves

    window = _window_tracks(tracks, s0, s1)
    frames = np.arange(s0, s1 + 1, dtype=float)
    played = playback_pose(tracks, frames)
    channels = retarget.solve_pose(played)
    curves, _ = mmd_fcurves.track_fcurves(retarget, channels, window, played[:, :3], frame_offset=float(zero_frame + s0))
    if legs is not None:
        ik = {n: t for n, t in window.items() if "ＩＫ" in n}
        if ik:
            curves += [c for c in leg_ik.target_curves(legs, retarget, ik, s1 - s0 + 1, frame_offset=float(zero_frame + s0))
                       if c.data_path.endswith("location")]
    return curves


def apply_plan(obj, new_plan, *, model) -> dict:
    """Direct ``obj``'s action to ``new_plan``: the changed bars' regions keyed anew (module doc).

    Returns {"bars": [(first, last) bar numbers changed], "keys": F-curve points written}.
    """
    from ..core import directing
    from .leg_ik import find_leg_ik
    from .properties import bone_map_for
    from .retarget import Retarget, RigRest

    action, plan, motion, zero = read_direction(obj)
    runs = directing.changed_runs(plan.rendering, new_plan.rendering)
    if not runs:
        store_plan_only(action, new_plan)
        return {"bars": [], "keys": 0}
    new_motion = directing.splice(motion, plan, new_plan, model)
    tracks = new_motion.bone_tracks()
    n_frames = directing.song_frames(plan)
    retarget = Retarget(RigRest.from_object(obj), bone_map_for(obj))
    legs = find_leg_ik(obj, retarget) if any("ＩＫ" in n for n in tracks) else None
    by_path = _fcurves_by_path(action, obj)
    grid = plan.grid()
    written = 0
    for lo, hi in runs:
        a, b = int(plan.bars[lo]), int(plan.bars[hi])
        first, last = directing.region_frames(grid, a, b, n_frames)
        s0, s1 = max(0, first - WINDOW_MARGIN), min(n_frames - 1, last + WINDOW_MARGIN)
        for keys in _region_curves(obj, retarget, legs, tracks, s0, s1, zero):
            fc = by_path.get((keys.data_path, keys.index))
            if fc is None:
                continue
            keyframes.replace_keys_between(fc, keys, zero + first, zero + last)
            written += int(np.sum((keys.frames >= zero + first) & (keys.frames <= zero + last)))
    from ..core.motion.vmd_file import serialize_vmd

    _store_tracks(action, serialize_vmd(new_motion))
    store_plan_only(action, new_plan)
    numbers = plan.numbers()
    return {"bars": [(int(numbers[lo]), int(numbers[hi])) for lo, hi in runs], "keys": written}


def store_plan_only(action, plan) -> None:
    action[PLAN_PROPERTY] = json.dumps(plan.to_json(), ensure_ascii=False)


def locked_bar_frames(plan, zero_frame: int) -> list[int]:
    """The scene frames where the plan's locked bars start (its bar markers there: ``markers.LOCK_MARK``)."""
    idx = np.flatnonzero(plan.locked)
    if idx.size == 0:
        return []
    times = np.asarray(plan.grid().position_to_time(np.asarray(plan.bars, dtype=float)[idx]))
    return [int(round(zero_frame + t * plan.settings["fps"])) for t in np.atleast_1d(times)]


def locked_text(plan) -> str:
    """``1–8, 20``: the locked bars (bar numbers), or ""."""
    from ..core import directing

    return directing.bar_runs_text(directing.locked_runs(plan))
