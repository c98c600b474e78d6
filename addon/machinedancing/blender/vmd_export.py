# SPDX-License-Identifier: GPL-3.0-or-later
"""Export of an armature's action as VMD.

Export reads the action's F-curves at every frame (vectorised for constant,
linear and bezier segments), converts the rig's pose back into MMD's 79-d pose
(:meth:`.retarget.Retarget.pose_from_channels`) and writes FK keys for the 20
pose bones, with IK switched off by a property frame.  An action keyed through
the rig's MMD leg IK (:mod:`.leg_ik`: its target bones keyed, the IK on) keeps its
legs as they are: 足ＩＫ / つま先ＩＫ keys where the targets are, the legs' FK keys
as keyed (where MMD's IK starts) and IK on by property frames where the
constraints' influence is.  An action keyed on every
frame gets reduced keys (:mod:`..core.motion.keyreduce`); otherwise keys sit where the
bone's F-curves have keys, handles become VMD curve bytes (the inverse of the
import's refit for rotations), and any segment MMD would not play back within
:data:`EXPORT_ROTATION_TOLERANCE_DEG` / :data:`EXPORT_LOCATION_TOLERANCE` gets a
key per frame.  Blender frame F is VMD frame F - 1.

Import: :mod:`.vmd_import`.
"""
from __future__ import annotations

import numpy as np

import bpy

from ..core.motion import quat, vmd
from ..core.motion.curves import bezier_parameter
from ..core.errors import UserInputError
from ..core.motion.keyfit import bezier_y, fit_y_controls, segment_samples, slerp_parameter
from ..core.motion.skeleton import POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD
from . import keyframes, leg_ik, mmd_fcurves
from .armature import IK_BONES
from .keyframes import location_path, rotation_path
from .mmd_fcurves import LINEAR_CONTROLS, LINEAR_CURVE, matching_channels
from .retarget import BoneMap, Retarget, RigRest
from .vmd_import import FRAME_OFFSET

#: Largest differences MMD's playback of exported keys may have from the action where the export
#: keeps the action's keys: degrees (1.5 x the import's ``mmd_fcurves.ROTATION_TOLERANCE_DEG``, so
#: that an imported VMD's own keys pass) and MMD units.
EXPORT_ROTATION_TOLERANCE_DEG = 0.0075
EXPORT_LOCATION_TOLERANCE = 1e-4
#: A bone keyed on at least this share of the action's frames counts as keyed every frame; when
#: nearly all are, export reduces the keys (see ``export_vmd``).
DENSE_KEY_SHARE = 0.9
#: VMD frames per second.
VMD_FPS = 30.0


class ExportError(UserInputError):
    """An armature or action that cannot be exported as VMD."""


# --------------------------------------------------------------------------- segments

def _segments(key_frames: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``frames (T,)``: the index k of the segment (k-1, k] it lies in (0: hold
    before the first key, K: hold after the last) and its progress u in [0, 1]."""
    k = np.searchsorted(key_frames, frames, side="left")  # first key >= frame
    K = key_frames.shape[0]
    u = np.zeros(frames.shape[0])
    inside = (k > 0) & (k < K)
    f0 = key_frames[np.clip(k - 1, 0, K - 1)]
    f1 = key_frames[np.clip(k, 0, K - 1)]
    u[inside] = (frames[inside] - f0[inside]) / (f1[inside] - f0[inside])
    at_key = (k < K) & (key_frames[np.clip(k, 0, K - 1)] == frames)
    u[at_key] = 1.0
    return k, u


def _bezier_y_at_x(u: np.ndarray, x1, y1, x2, y2) -> np.ndarray:
    """y of the cubic bezier (0,0) (x1,y1) (x2,y2) (1,1) where its x is ``u``; x1, x2 in [0, 1]. (N,) arrays."""
    return bezier_y(bezier_parameter(u, x1, x2), y1, y2)


def _mmd_rotation_curves(key_frames: np.ndarray, key_values: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """MMD curve bytes (K, 4) whose slerp follows Blender's component-wise F-curves with ``controls``.

    The inverse of :func:`.mmd_fcurves.sparse_keys`' handle refit: x bytes from the handles, y bytes
    fitted (least squares at every whole and half frame) to e(u) = the slerp parameter of the
    F-curves' t(u); MMD's 0..127 grid.
    """
    K = key_frames.shape[0]
    out = np.clip(np.round(controls * 127.0), 0, 127)
    if K < 2:
        return out.astype(np.uint8)
    seg, u = segment_samples(np.diff(key_frames).astype(np.int64))
    c = controls[1:][seg]
    t = bezier_y(bezier_parameter(u, c[:, 0], c[:, 2]), c[:, 1], c[:, 3])
    dots = np.clip(np.abs(np.sum(key_values[1:] * key_values[:-1], axis=-1)), 0.0, 1.0)
    e = slerp_parameter(t, np.arccos(dots)[seg])
    x = out[1:][seg] / 127.0
    s_mmd = bezier_parameter(u, x[:, 0], x[:, 2])
    straight = (out[1:, 0] == out[1:, 1]) & (out[1:, 2] == out[1:, 3])
    starts = np.searchsorted(seg, np.arange(K - 1))
    y = fit_y_controls(seg, s_mmd, e, np.ones_like(e), controls[1:, [1, 3]], starts)
    fitted = np.clip(np.round(y * 127.0), 0, 127)
    keep_linear = straight & np.all(np.abs(fitted - out[1:, [1, 3]]) <= 1, axis=-1)
    out[1:, [1, 3]] = np.where(keep_linear[:, None], out[1:, [1, 3]], fitted)
    return out.astype(np.uint8)


# --------------------------------------------------------------------------- import


# --------------------------------------------------------------------------- export

def _evaluate_channels(obj, action, bones, frames: np.ndarray, cache: dict | None = None):
    """Rotation (T, 4) xyzw and location (T, 3) of ``bones`` from the action at ``frames``.

    Returns:
        rotations, locations (dicts of arrays; bones without curves absent) and
        key frames per bone (sorted unique floats).
    """
    fcurves = keyframes.action_fcurves(action, obj)
    by_path = {}
    if fcurves is not None:
        for fc in fcurves:
            by_path[(fc.data_path, fc.array_index)] = fc
    rotations, locations, key_frames = {}, {}, {}
    for name in bones:
        pb = obj.pose.bones[name]
        kfs = []
        rq = [by_path.get((rotation_path(name), i)) for i in range(4)]
        re_ = [by_path.get((f'pose.bones["{bpy.utils.escape_identifier(name)}"].rotation_euler', i))
               for i in range(3)]
        if any(rq) and pb.rotation_mode == "QUATERNION":
            rest = (1.0, 0.0, 0.0, 0.0)
            wxyz = np.array([evaluate_fcurve(fc, frames, cache) if fc else np.full(frames.shape, rest[i])
                             for i, fc in enumerate(rq)]).T
            rotations[name] = wxyz[:, [1, 2, 3, 0]]
            kfs += [_key_frames(fc, cache) for fc in rq if fc]
        elif any(re_) and pb.rotation_mode in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
            from mathutils import Euler
            e = np.array([evaluate_fcurve(fc, frames, cache) if fc else np.zeros(frames.shape) for fc in re_]).T
            q = np.array([tuple(Euler(v, pb.rotation_mode).to_quaternion()) for v in e])
            rotations[name] = q[:, [1, 2, 3, 0]]
            kfs += [_key_frames(fc, cache) for fc in re_ if fc]
        loc = [by_path.get((location_path(name), i)) for i in range(3)]
        if any(loc):
            locations[name] = np.array([evaluate_fcurve(fc, frames, cache) if fc else np.zeros(frames.shape)
                                        for fc in loc]).T
            kfs += [_key_frames(fc, cache) for fc in loc if fc]
        key_frames[name] = np.unique(np.concatenate(kfs)) if kfs else np.array([])
    return rotations, locations, key_frames, by_path


def evaluate_fcurve(fc, frames: np.ndarray, cache: dict | None = None) -> np.ndarray:
    """``fc.evaluate`` at every frame (T,), vectorised for constant, linear and bezier segments.

    Segments of other kinds (easing), curves with modifiers or linear extrapolation,
    and bezier handles reaching outside their segment (which Blender corrects) fall
    back to ``fc.evaluate``.
    """
    frames = np.asarray(frames, dtype=float)
    kf, kv, hl, hr, ip = _fcurve_arrays(fc, cache)
    n = kf.shape[0]
    if n == 0 or len(fc.modifiers) or fc.extrapolation != "CONSTANT":
        return np.array([fc.evaluate(f) for f in frames])
    out = np.empty(frames.shape[0])
    k = np.searchsorted(kf, frames, side="right") - 1          # key at or before each frame
    before, after = k < 0, k >= n - 1
    out[before] = kv[0]
    out[after] = kv[-1]
    inside = ~(before | after)
    i = k[inside]
    f = frames[inside]
    f0, f1, v0, v1 = kf[i], kf[i + 1], kv[i], kv[i + 1]
    u = (f - f0) / (f1 - f0)
    val = np.full(f.shape[0], np.nan)
    kind = ip[i]
    const, lin, bez = (keyframes.INTERPOLATION[n_] for n_ in ("CONSTANT", "LINEAR", "BEZIER"))
    val[kind == const] = v0[kind == const]
    sel = kind == lin
    val[sel] = v0[sel] + u[sel] * (v1[sel] - v0[sel])
    sel = kind == bez
    if np.any(sel):
        df, dv = (f1 - f0)[sel], (v1 - v0)[sel]
        x1 = (hr[i[sel], 0] - f0[sel]) / df
        x2 = (hl[i[sel] + 1, 0] - f0[sel]) / df
        inside_x = (x1 >= 0) & (x1 <= 1) & (x2 >= 0) & (x2 <= 1)
        safe = np.where(dv == 0, 1.0, dv)
        y1 = (hr[i[sel], 1] - v0[sel]) / safe
        y2 = (hl[i[sel] + 1, 1] - v0[sel]) / safe
        y = _bezier_y_at_x(u[sel], x1, y1, x2, y2)
        # a flat segment (dv = 0) with raised handles still bulges: evaluate those by Blender
        flat_ok = (dv != 0) | ((hr[i[sel], 1] == v0[sel]) & (hl[i[sel] + 1, 1] == v0[sel]))
        good = inside_x & flat_ok
        vals = np.where(good, v0[sel] + y * dv, np.nan)
        val[sel] = vals
    out[inside] = val
    missing = np.flatnonzero(np.isnan(out))
    for j in missing:
        out[j] = fc.evaluate(frames[j])
    return out


def _key_frames(fc, cache: dict | None = None) -> np.ndarray:
    return _fcurve_arrays(fc, cache)[0]


def _fcurve_arrays(fc, cache: dict | None = None):
    """(frames (n,), values (n,), handle_left (n, 2), handle_right (n, 2), interpolation (n,) int) of a curve.

    ``cache``: a dict kept for the duration of one export (keyed by the curve's address).
    """
    key = fc.as_pointer()
    cached = cache.get(key) if cache is not None else None
    if cached is not None:
        return cached
    kp = fc.keyframe_points
    n = len(kp)
    co = np.empty(2 * n, dtype=np.float32)
    hl = np.empty(2 * n, dtype=np.float32)
    hr = np.empty(2 * n, dtype=np.float32)
    ip = np.empty(n, dtype=np.int32)
    kp.foreach_get("co", co)
    kp.foreach_get("handle_left", hl)
    kp.foreach_get("handle_right", hr)
    kp.foreach_get("interpolation", ip)
    co = co.reshape(n, 2).astype(float)
    out = (co[:, 0], co[:, 1], hl.reshape(n, 2).astype(float), hr.reshape(n, 2).astype(float), ip)
    if cache is not None:
        cache[key] = out
    return out


def _controls_from_fcurves(fcurves, f0: np.ndarray, f1: np.ndarray, cache: dict | None = None) -> np.ndarray:
    """Bezier controls (S, 4) x1, y1, x2, y2 (0..1 units) of the segments f0 -> f1 (S,) from handles.

    Each segment takes the F-curve that changes most over it (its handles shape the
    others alike when they came from a VMD); a segment that is not one bezier
    segment of that curve (keys elsewhere, other interpolation) gets the linear curve.
    """
    S = f0.shape[0]
    out = np.broadcast_to(LINEAR_CONTROLS, (S, 4)).astype(float)
    best = np.zeros(S)
    bezier = keyframes.INTERPOLATION["BEZIER"]
    for fc in fcurves:
        if fc is None:
            continue
        frames, values, hl, hr, ip = _fcurve_arrays(fc, cache)
        n = frames.shape[0]
        if n < 2:
            continue
        i0 = np.clip(np.searchsorted(frames, f0 - 1e-3), 0, n - 2)
        ok = (np.abs(frames[i0] - f0) < 1e-3) & (np.abs(frames[i0 + 1] - f1) < 1e-3)
        dv = values[i0 + 1] - values[i0]
        take = ok & (np.abs(dv) > best)
        if not np.any(take):
            continue
        best[take] = np.abs(dv[take])
        i = i0[take]
        df = frames[i + 1] - frames[i]
        d = dv[take]
        c = np.stack([(hr[i, 0] - frames[i]) / df, (hr[i, 1] - values[i]) / d,
                      (hl[i + 1, 0] - frames[i]) / df, (hl[i + 1, 1] - values[i]) / d], axis=-1)
        c[:, [0, 2]] = np.clip(c[:, [0, 2]], 0.0, 1.0)
        c[ip[i] != bezier] = LINEAR_CONTROLS
        out[take] = c
    return out


def _export_track(name: str, dense_rot: np.ndarray | None, dense_loc: np.ndarray | None, key_frames: np.ndarray,
                  curves: np.ndarray):
    """A VMD track whose MMD playback matches ``dense_*`` (T, .) within tolerance.

    ``key_frames (K,)`` candidate VMD frames, ``curves (K, 4, 4)`` their interpolation.
    """
    from ..core.motion import curves as mmd_curves
    from ..core.motion.vmd import BoneTrack

    T = (dense_rot if dense_rot is not None else dense_loc).shape[0]
    frames = np.arange(T, dtype=float)
    kf = key_frames.astype(np.int64)
    cv = curves.copy()
    for _ in range(2):
        rot = dense_rot[kf] if dense_rot is not None else None
        loc = dense_loc[kf] if dense_loc is not None else None
        track = BoneTrack.linear(name, kf, loc, rot)
        track.interpolation = cv
        p_loc, p_rot = mmd_curves.sample_track(track, frames)
        err_bad = np.zeros(T, dtype=bool)
        if dense_rot is not None:
            cos_half = np.abs(np.sum(quat.normalize(p_rot) * quat.normalize(dense_rot), axis=-1))
            err_bad |= np.degrees(2.0 * np.arccos(np.clip(cos_half, 0.0, 1.0))) > EXPORT_ROTATION_TOLERANCE_DEG
        if dense_loc is not None:
            err_bad |= np.max(np.abs(p_loc - dense_loc), axis=-1) > EXPORT_LOCATION_TOLERANCE
        if not np.any(err_bad):
            return track
        seg, _ = _segments(kf.astype(float), frames)
        K = kf.shape[0]
        dense_mask = np.zeros(T, dtype=bool)
        for s in np.unique(seg[err_bad]):
            lo = 0 if s == 0 else int(kf[s - 1])
            hi = T - 1 if s == K else int(kf[s])
            dense_mask[lo:hi + 1] = True
        new_kf = np.union1d(kf, np.flatnonzero(dense_mask)).astype(np.int64)
        kf, cv = new_kf, mmd_fcurves.merged_curves(kf, cv, new_kf)
    return track


def export_vmd(armature_obj, path, *, bone_map: BoneMap | None = None, action=None,
               model_name: str = "MachineDancing", reduce_keys: bool = True, tolerance=None,
               progress=None) -> dict:
    """Write the armature's action as a VMD of FK keys for the 20 pose bones (IK off), and where the
    action keys the rig's leg IK (:mod:`.leg_ik`) with it on, the 足ＩＫ / つま先ＩＫ keys with IK on.

    Blender frame F is VMD frame F - 1; frames before Blender frame 1 are dropped.  An action
    keyed on every frame (:data:`DENSE_KEY_SHARE`) gets reduced keys when ``reduce_keys``
    (:func:`..core.motion.dance_keys.reduce_pose` within ``tolerance``, a :class:`..core.motion.keyreduce.Tolerance`,
    default 1° and 0.02 units; keys prefer the scene's timeline markers and the frames half way
    between them); otherwise keys sit where the action's are.

    Returns:
        {"frames": (first, last) VMD frames, "keys": bone keys written, "reduced": bool}.
    """
    from ..core.motion import vmd_file
    from .properties import bone_map_for

    progress = progress or (lambda f, m: None)
    cache: dict = {}
    bone_map = bone_map or bone_map_for(armature_obj)
    bone_map.check(armature_obj.name)
    ad = armature_obj.animation_data
    action = action or (ad.action if ad is not None else None)
    if action is None:
        raise ExportError(f"{armature_obj.name}: has no action to export; generate or import a dance first")
    retarget = Retarget(RigRest.from_object(armature_obj), bone_map)
    f_lo, f_hi = (float(x) for x in action.frame_range)
    first = max(int(np.floor(f_lo)), FRAME_OFFSET)
    last = int(np.ceil(f_hi))
    if last < first:
        raise ExportError(f"{armature_obj.name}: action {action.name!r} has no keys at or after frame "
                          f"{FRAME_OFFSET}; VMD frames start at Blender frame {FRAME_OFFSET}")
    frames = np.arange(first, last + 1, dtype=float)
    T = frames.shape[0]
    progress(0.1, "reading the action")
    bones = [retarget.rig.names[i] for i in retarget.order]
    rotations, locations, key_frames, by_path = _evaluate_channels(armature_obj, action, bones, frames, cache)
    pose = retarget.pose_from_channels(rotations, locations, T)
    progress(0.6, "fitting VMD keys")
    vmd_offset = first - FRAME_OFFSET
    reduced = reduce_keys and _keyed_every_frame(key_frames, retarget, T)
    if reduced:
        tracks = _reduced_tracks(pose, bpy.context.scene, first, tolerance, vmd_offset)
    else:
        tracks = _tracks_at_keys(retarget, pose, key_frames, locations, by_path, cache, first, T, vmd_offset)
    legs = _ik_keyed_legs(armature_obj, retarget, by_path, frames, cache)
    if legs is None:
        ik_states = [(0, {name: False for name in IK_BONES})]
    else:
        ik_tracks, ik_states = _ik_leg_tracks(armature_obj, action, legs, retarget, by_path, cache, frames, first,
                                              reduced, vmd_offset)
        tracks.update(ik_tracks)
    motion = vmd.VmdMotion.from_bone_tracks(tracks, model_name=model_name, ik_enabled=ik_states[0][1])
    motion.properties = [vmd.PropertyFrame.make(max(f, 0), True, states) for f, states in ik_states]
    progress(0.9, "writing")
    vmd_file.write_vmd(motion, path)
    progress(1.0, "done")
    return {"frames": (vmd_offset, vmd_offset + T - 1), "keys": int(sum(len(t) for t in tracks.values())),
            "reduced": bool(reduced)}


def _keyed_every_frame(key_frames: dict, retarget, T: int) -> bool:
    """Whether nearly every mapped bone (all but a tenth) has keys on at least
    :data:`DENSE_KEY_SHARE` of the T frames (an imported hand-made dance keeps some bones sparse)."""
    counts = np.array([key_frames.get(b, np.array([])).shape[0] for b in retarget.keyed_bones])
    return T > 2 and counts.shape[0] > 0 and float(np.mean(counts >= DENSE_KEY_SHARE * T)) >= 0.9


def _preferred_frames(scene, first: int, T: int) -> np.ndarray | None:
    """(T,) bool: the timeline markers (beats) and the frames half way between them, at Blender frames
    first, first + 1, ... (None when there are none)."""
    marks = np.unique([m.frame for m in scene.timeline_markers]) if scene is not None else np.array([])
    preferred = np.zeros(T, dtype=bool)
    if marks.shape[0]:
        halves = np.round(0.5 * (marks[1:] + marks[:-1])).astype(np.int64)
        at = np.concatenate([marks, halves]).astype(np.int64) - first
        preferred[at[(at >= 0) & (at < T)]] = True
    return preferred if preferred.any() else None


def _reduced_tracks(pose: np.ndarray, scene, first: int, tolerance, vmd_offset: int) -> dict:
    """Reduced VMD tracks of the poses (T, 79) at Blender frames first, first + 1, ...; keys prefer
    the timeline markers (beats) and the frames half way between them."""
    from ..core.motion import dance_keys, keyreduce

    reduced = keyreduce.reduce_tracks(dance_keys.pose_tracks(pose), fps=VMD_FPS,
                                      preferred=_preferred_frames(scene, first, pose.shape[0]), tolerance=tolerance)
    return {t.name: t for t in dance_keys.reduced_bone_tracks(reduced, pose, frame_offset=vmd_offset)}


def _ik_keyed_legs(obj, retarget, by_path, frames: np.ndarray, cache):
    """The rig's leg IK (:func:`.leg_ik.find_leg_ik`) when the action keys its target bones' locations
    (足ＩＫ at least) and has the IK on at some frame (the constraints' influence, keyed or not), else
    None: the legs export as FK."""
    legs = leg_ik.find_leg_ik(obj, retarget)
    if legs is None or not all(any((location_path(legs.targets[n]), i) in by_path for i in range(3))
                               for n in leg_ik.REQUIRED):
        return None
    on = _ik_on(obj, legs, by_path, frames, cache)
    return legs if any(v.any() for v in on.values()) else None


def _ik_on(obj, legs, by_path, frames: np.ndarray, cache) -> dict:
    """{MMD IK bone: (T,) bool} whether the rig's IK constraint for it is on (influence at least 0.5)."""
    out = {}
    for bone, name, ik in legs.constraints:
        path = (f'pose.bones["{bpy.utils.escape_identifier(bone)}"]'
                f'.constraints["{bpy.utils.escape_identifier(name)}"].influence')
        fc = by_path.get((path, 0))
        influence = (evaluate_fcurve(fc, frames, cache) if fc is not None
                     else np.full(frames.shape, obj.pose.bones[bone].constraints[name].influence))
        out[ik] = influence >= 0.5
    return out


def _ik_leg_tracks(obj, action, legs, retarget, by_path, cache, frames: np.ndarray, first: int, reduced: bool,
                   vmd_offset: int) -> tuple[dict, list]:
    """The leg IK bones' VMD tracks (where the rig's target bones are: at the action's keys, or reduced
    when ``reduced``, a held foot one segment) and the IK states ``[(VMD frame, {IK bone: on})]`` at
    every change (an IK bone the rig lacks: off)."""
    from ..core.motion import dance_keys
    from ..core.motion.keyreduce import Tolerance, TrackSamples

    T = frames.shape[0]
    bones = list(legs.targets.values())
    rotations, locations, key_frames, _ = _evaluate_channels(obj, action, bones, frames, cache)
    goals, turns = leg_ik.goals_from_locations(legs, retarget, locations, T, rotations)
    for name in IK_BONES:                                        # an IK bone the rig lacks: at rest (and off)
        goals.setdefault(name, np.broadcast_to(STANDARD.rest_heads[STANDARD.index(name)], (T, 3)))
    parents = {name: parent for name, _, parent in dance_keys.LEG_IK_BONES}
    turns = {ik: quat.make_continuous(q, axis=0) for ik, q in turns.items()
             if np.degrees(quat.angle_between(q, quat.identity())).max() > EXPORT_ROTATION_TOLERANCE_DEG}
    vmd_locations = dance_keys.ik_locations_from_goals(goals, turns)
    tracks = {}
    preferred = _preferred_frames(bpy.context.scene, first, T) if reduced else None
    for ik, bone in legs.targets.items():
        dense = vmd_locations[ik]
        turn = turns.get(ik)
        up = turns.get(parents[ik]) if parents[ik] is not None else None
        if turn is not None and up is not None:             # its own turn, in its parent's frame
            turn = quat.multiply(quat.conjugate(up), turn)
            turn = turn if np.degrees(quat.angle_between(turn, quat.identity())).max() > EXPORT_ROTATION_TOLERANCE_DEG \
                else None
        if turn is not None:
            track = _location_track(ik, bone, dense, locations.get(bone), key_frames.get(bone, np.array([])),
                                    by_path, cache, first, T, dense_rot=turn)
        elif reduced:
            keys = dance_keys.reduce_held(TrackSamples(ik, locations=dense), np.ones(T, dtype=bool), fps=VMD_FPS,
                                          preferred=preferred,
                                          tolerance=Tolerance(position=dance_keys.IK_POSITION_TOLERANCE))
            values = getattr(keys, "held_values", dense)
            track = vmd.BoneTrack.linear(ik, keys.frames[0], locations=values[keys.frames[0]])
            track.interpolation = np.asarray(keys.curves[0], dtype=np.uint8).copy()
        else:
            track = _location_track(ik, bone, dense, locations.get(bone), key_frames.get(bone, np.array([])),
                                    by_path, cache, first, T)
        track.frames = np.asarray(track.frames, dtype=np.int64) + vmd_offset
        tracks[ik] = track
    on = _ik_on(obj, legs, by_path, frames, cache)
    for name in IK_BONES:
        on.setdefault(name, np.zeros(T, dtype=bool))
    changes = np.flatnonzero(np.r_[True, np.any([v[1:] != v[:-1] for v in on.values()], axis=0)])
    states = [(int(k) + vmd_offset, {ik: bool(on[ik][k]) for ik in IK_BONES}) for k in changes]
    return tracks, states


def _tracks_at_keys(retarget, pose, key_frames, locations, by_path, cache, first: int, T: int,
                    vmd_offset: int) -> dict:
    """VMD tracks keyed where the action's bones are, curves from their handles (see the module)."""
    bone = retarget.translation_bone
    tracks = {POSE_POSITION_BONE: _location_track(POSE_POSITION_BONE, bone, pose[:, :3], locations.get(bone),
                                                  key_frames.get(bone, np.array([])), by_path, cache, first, T)}
    for k, role in enumerate(POSE_ROTATION_BONES):
        bone = retarget.map.get(role)
        dense_rot = quat.make_continuous(pose[:, 3 + 4 * k:7 + 4 * k], axis=0)
        kf = _vmd_key_frames(key_frames.get(bone, np.array([])) if bone is not None else np.array([]), first, T)
        curves = np.broadcast_to(LINEAR_CURVE, (kf.shape[0], 4, 4)).copy()
        if bone is not None and kf.shape[0] > 1:
            seg0 = (kf[:-1] + first).astype(float)
            seg1 = (kf[1:] + first).astype(float)
            rq = [by_path.get((rotation_path(bone), i)) for i in range(4)]
            controls = np.vstack([LINEAR_CONTROLS, _controls_from_fcurves(rq, seg0, seg1, cache)])
            curves[:, 3] = _mmd_rotation_curves(kf.astype(float), dense_rot[kf], controls)
        tracks[role] = _export_track(role, dense_rot, None, kf, curves)
    for track in tracks.values():
        track.frames = np.asarray(track.frames, dtype=np.int64) + vmd_offset
    return tracks


def _vmd_key_frames(key_frames: np.ndarray, first: int, T: int) -> np.ndarray:
    """(K,) VMD frames 0..T-1 of an F-curve's key frames (Blender frames; frame ``first`` is VMD 0), at
    least one."""
    kf = np.unique(np.clip(np.round(key_frames - first), 0, T - 1)).astype(np.int64)
    return kf if kf.shape[0] else np.array([0])


def _location_curves(bone: str, dense_loc: np.ndarray, rig_loc, by_path, cache, seg0, seg1) -> np.ndarray:
    """MMD curve bytes (S, 3, 4) of the X, Y, Z channels of a location track ``dense_loc (T, 3)`` over
    segments seg0 -> seg1 (S,) (Blender frames), from the handles of the rig channel of ``bone``'s
    location ``rig_loc (T, 3)`` that moves with each."""
    source_channel = matching_channels(dense_loc, rig_loc)
    lq = [by_path.get((location_path(bone), i)) for i in range(3)]
    out = np.empty((seg0.shape[0], 3, 4), dtype=np.uint8)
    for m in range(3):
        c = _controls_from_fcurves([lq[source_channel[m]]], seg0, seg1, cache)
        out[:, m] = np.clip(np.round(c * 127.0), 0, 127).astype(np.uint8)
    return out


def _location_track(role: str, bone: str, dense_loc: np.ndarray, rig_loc, key_frames: np.ndarray, by_path, cache,
                    first: int, T: int, dense_rot: np.ndarray | None = None):
    """The VMD location track of ``role`` playing ``dense_loc (T, 3)`` (and ``dense_rot (T, 4)``, a
    turning IK bone's) keyed where rig ``bone``'s F-curves are (``key_frames``, Blender frames), curves
    from their handles (VMD frames 0..T-1)."""
    kf = _vmd_key_frames(key_frames, first, T)
    curves = np.broadcast_to(LINEAR_CURVE, (kf.shape[0], 4, 4)).copy()
    if kf.shape[0] > 1:
        seg0, seg1 = (kf[:-1] + first).astype(float), (kf[1:] + first).astype(float)
        curves[1:, :3] = _location_curves(bone, dense_loc, rig_loc, by_path, cache, seg0, seg1)
        if dense_rot is not None:
            rq = [by_path.get((rotation_path(bone), i)) for i in range(4)]
            controls = np.vstack([LINEAR_CONTROLS, _controls_from_fcurves(rq, seg0, seg1, cache)])
            curves[:, 3] = _mmd_rotation_curves(kf.astype(float), dense_rot[kf], controls)
    return _export_track(role, dense_rot, dense_loc, kf, curves)
