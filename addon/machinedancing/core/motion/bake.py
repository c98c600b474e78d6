# SPDX-License-Identifier: GPL-3.0-or-later
"""Baking a VMD motion into the paper's 79-d pose sequence and joint positions.

:func:`bake_motion` samples the motion's bone tracks (MMD bezier curves, any
fractional frame), poses an MMD *source rig*, runs MMD's IK on it and folds the
result onto the standard skeleton (:data:`.skeleton.STANDARD`).

The source rig (which semi-standard bones, where, folded into what): :mod:`.source_rig`.

A bone that is not keyed rests, so a motion for a model without these bones
bakes the same as on that model.  Translations are applied to the movable bones
only (全ての親, センター, グルーブ, 足IK親, 足ＩＫ, つま先ＩＫ: the standard model's
movable bones); a VMD's location values on other bones are ignored, as MMD does
for bones that cannot move.  Twist keys are reduced to their twist about the
bone's fixed axis (MMD twist bones turn about that axis only), which makes their
fold exact.  Bone names the rig does not know (fingers, hair, eyes, ...) are
ignored.

IK (see :mod:`.ik`): 足ＩＫ (links ひざ → 足, goal 足ＩＫ, effector 足首) and then
つま先ＩＫ (link 足首, effector つま先), each frame starting from its keyed
rotations, only on frames where the motion's IK property frames leave the IK
bone on (off: the keyed FK rotations stay).

The pose vector (T, 79): the centre position, then the 19 quaternions of
:data:`.skeleton.POSE_ROTATION_BONES`.  Each quaternion is the bone's rotation
relative to its parent in the standard skeleton, computed from world
rotations of the source rig (after IK), so the world rotation of every pose
bone is reproduced exactly: 上半身 and 下半身 carry the whole centre chain
(全ての親 ⊗ センター ⊗ グルーブ ⊗ 腰), 足 carries 腰キャンセル, 腕 its 腕捩 and ひじ
its 手捩.  The position is where the pose's centre must be for 下半身 to sit
where the rig puts it: ``head(下半身) in the world - rest head(下半身)``; with
an unrotated centre chain that is exactly the world translation of the centre
(what a VMD keys on センター, combined with 全ての親 and グルーブ).  Hence
``STANDARD.joints_from_pose(pose)`` reproduces the baked joints of the legs
exactly and those of the upper body (上半身 and everything above it) up to
``(R - I)(head(上半身) - head(下半身))`` where R is the centre chain's world
rotation: 0 while the centre only turns about the vertical, at most 0.117
units (0.9 cm) for any turn, because the two heads are 0.0586 units apart.
The centre's own joint (a pivot with no body of its own) is off by
``(R - I)(head(センター) - head(下半身))``.  ``joints`` are always the rig's true
world positions (what MMD shows), IK bones included.
Quaternion signs are continuous over time (in time order, whatever order
``frames`` has) and w >= 0 on the earliest frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import ik, quat
from ..errors import UserInputError, VmdFormatError
from ..fileio import savez_atomic
from .skeleton import POSE_DIM, POSE_POSITION_BONE, POSE_ROTATION_BONES, STANDARD, Skeleton
from .source_rig import SourceRig, _rig_for

__all__ = ["BakedMotion", "bake_motion", "bake_poses", "default_frames", "save_baked", "source_bone_names",
           "MAX_SAMPLES"]

#: Most samples one bake makes: two hours at MMD's 30 fps (no dance a user bakes or imports is
#: longer; the training pipeline itself takes at most an hour per dance).  A longer request is
#: refused before anything is allocated per sample: a stray key far beyond the dance's end
#: (a 305-byte file with one key at frame 999,990) made the old cap of 10^6 samples take 48 s
#: and 3 GB.  A bake holds about 1 KB per sample (pose float32, joints float64) plus one chunk's
#: working memory (~90 MB), so the longest accepted bake peaks near 300 MB (the bake command,
#: writing the .npz included, at 350 MB resident).
MAX_SAMPLES = 216_000
#: Frames baked per chunk (bounds the working memory).
_CHUNK = 16384


@dataclass(frozen=True)
class BakedMotion:
    """A motion baked onto the standard skeleton.

    Attributes:
        pose: (T, 79) float32: centre position (MMD units) + 19 quaternions x, y, z, w
            in :data:`.skeleton.POSE_ROTATION_BONES` order.
        joints: (T, J, 3) float64 world positions of the skeleton's J bones
            (after IK), MMD units.
        joint_names: the J Japanese bone names (``skeleton.names``).
        fps: the sampling rate asked for (30.0 unless given).
        frames: (T,) float64 VMD frame numbers sampled (frame f is at f / 30 s).
    """

    pose: np.ndarray
    joints: np.ndarray
    joint_names: tuple[str, ...]
    fps: float
    frames: np.ndarray


# ---------------------------------------------------------------------------- the source rig


# ---------------------------------------------------------------------------- baking

def default_frames(motion, fps: float = 30.0) -> np.ndarray:
    """VMD frames (T,) at ``fps`` from frame 0 to the motion's last bone key."""
    if not (isinstance(fps, (int, float, np.floating, np.integer)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    bone_frames = motion.bones["frame"]
    if bone_frames.shape[0] == 0:
        raise VmdFormatError("has no bone keys, so there is no motion to bake; give a dance VMD "
                             "(not a camera, light or morph-only file)",
                             path=motion.path, section="bone keys")
    last = float(bone_frames.max())
    count = math.floor(last / 30.0 * fps + 1e-9) + 1
    if count > MAX_SAMPLES:
        raise UserInputError(
            f"{motion.path or 'motion'}: its last bone key is at frame {int(last)} "
            f"({last / 30.0 / 3600.0:.1f} h), {count} samples at {fps:g} fps, more than one bake "
            f"makes ({MAX_SAMPLES}, two hours at 30 fps); give a lower --fps, or trim the dance "
            f"(delete the keys beyond its end in MMD or a VMD editor)")
    return np.arange(count, dtype=float) * (30.0 / fps)


def bake_motion(motion, *, fps: float = 30.0, frames=None, skeleton: Skeleton = STANDARD) -> BakedMotion:
    """Bake a VMD motion into 79-d poses and joint positions (see the module docstring).

    Args:
        motion: a :class:`.vmd.VmdMotion`.
        fps: samples per second when ``frames`` is None: frames 0, 30/fps, ...
            up to the last bone key.  Recorded in the result either way.
        frames: (T,) VMD frame numbers to sample instead (fractional, any order;
            at most :data:`MAX_SAMPLES`, else ValueError: callers check first).
        skeleton: the skeleton to fold onto (its IK chains are solved).

    Returns:
        :class:`BakedMotion` with ``pose (T, 79) float32``, ``joints (T, J, 3)``,
        ``joint_names``, ``fps`` and ``frames (T,)``.
    """
    if frames is None:
        frames = default_frames(motion, fps)
    else:
        frames = _checked_frames(frames)
        if frames.shape[0] > MAX_SAMPLES:
            raise ValueError(f"at most {MAX_SAMPLES} frames per bake, got {frames.shape[0]}")
    T = frames.shape[0]
    chunks = _baked_chunks(motion, frames, skeleton)
    pose = np.empty((T, POSE_DIM), dtype=np.float32)
    joints = np.empty((T, skeleton.num_bones, 3))
    for rows, chunk_pose, chunk_joints in chunks:
        pose[rows] = chunk_pose
        joints[rows] = chunk_joints
    return BakedMotion(pose=pose, joints=joints, joint_names=tuple(skeleton.names),
                       fps=float(fps), frames=frames.copy())


def bake_poses(motion, frames, *, skeleton: Skeleton = STANDARD, tracks=None, ik_goals: bool = False):
    """The poses alone of :func:`bake_motion` at ``frames (T,)``: ``(T, 79) float32``, equal to
    ``bake_motion(motion, frames=frames).pose``, for any number of frames (no joints are kept,
    so about 320 bytes per frame; the caller bounds T, e.g. by the windows of a dance).
    ``tracks``: ``motion.bone_tracks()`` when the caller has it already.  ``ik_goals``: also return
    ``{IK bone: (T, 3)}``, the world heads of the skeleton's IK bones (where MMD's IK pulls: the
    ``joints`` of :func:`bake_motion` there), as ``(pose, goals)``."""
    frames = _checked_frames(frames)
    chunks = _baked_chunks(motion, frames, skeleton, tracks, joints=False)
    pose = np.empty((frames.shape[0], POSE_DIM), dtype=np.float32)
    names = [c.ik_bone for c in skeleton.ik_chains]
    goals = np.empty((frames.shape[0], len(names), 3)) if ik_goals else None
    for rows, chunk_pose, chunk_goals in chunks:
        pose[rows] = chunk_pose
        if ik_goals:
            goals[rows] = chunk_goals
    return (pose, {n: goals[:, k] for k, n in enumerate(names)}) if ik_goals else pose


def source_bone_names(skeleton: Skeleton = STANDARD) -> frozenset:
    """The bone names whose tracks a bake onto ``skeleton`` reads (its source rig's bones):
    ``motion.bone_tracks(names=...)`` of these is all :func:`bake_poses` needs."""
    return frozenset(_rig_for(skeleton).rig.names)


def _checked_frames(frames) -> np.ndarray:
    frames = np.asarray(frames, dtype=float).reshape(-1)
    if not np.all(np.isfinite(frames)):
        raise ValueError("frames must be finite VMD frame numbers")
    return frames


def _baked_chunks(motion, frames: np.ndarray, skeleton: Skeleton, tracks=None, *, joints: bool = True):
    """Yield ``(rows, pose (t, 79) float64, joints (t, J, 3))`` for chunks of ``frames (T,)``
    (``joints`` False: the IK goals (t, C, 3) instead, of the skeleton's C IK chains, and only the
    positions the pose needs are computed).

    Chunks go in time order (``rows`` a slice when ``frames`` is sorted, else indices), so
    that quaternion signs are made continuous chunk by chunk in float64 and no whole-length
    float64 array is needed.
    """
    rig = _rig_for(skeleton)
    tracks = motion.bone_tracks() if tracks is None else tracks
    rig_tracks = [tracks.get(n) for n in rig.rig.names]
    _check_key_values(motion, rig_tracks)
    ik_names = [c.ik_bone for c in skeleton.ik_chains]
    ik_on = {n: motion.ik_enabled(n, frames) for n in ik_names}
    T = frames.shape[0]
    in_order = bool(np.all(frames[1:] >= frames[:-1]))
    order = None if in_order else np.argsort(frames, kind="stable")

    def chunks():
        signs = _SignContinuity()
        for start in range(0, T, _CHUNK):
            rows = slice(start, min(T, start + _CHUNK)) if in_order else order[start:start + _CHUNK]
            chunk_pose, chunk_joints = _bake_chunk(rig, rig_tracks, frames[rows],
                                                   {n: v[rows] for n, v in ik_on.items()}, joints)
            signs.apply(chunk_pose)
            yield rows, chunk_pose, chunk_joints

    return chunks()       # the checks above run before the caller allocates anything


#: Largest |location| (MMD units, about 80 km) a key of a baked bone may have; beyond it
#: (or NaN / infinity) the file is damaged and the bake would be NaN.
MAX_KEY_LOCATION = 1e6


def _check_key_values(motion, rig_tracks) -> None:
    """Raise VmdFormatError if a bone the bake uses has a non-finite or absurd key value."""
    records = motion.bones
    if (np.all(np.abs(records["location"]) <= MAX_KEY_LOCATION)      # (False for NaN)
            and np.all(np.isfinite(records["rotation"]))):
        return                                  # no record of any bone is bad: nothing to look up
    for track in rig_tracks:
        if track is None or len(track) == 0:
            continue
        bad = ~(np.all(np.isfinite(track.locations) & (np.abs(track.locations) <= MAX_KEY_LOCATION), axis=1)
                & np.all(np.isfinite(track.rotations), axis=1))
        if np.any(bad):
            k = int(np.argmax(bad))
            frame = int(track.frames[k])
            # the record's byte offset (the later record wins when a bone has two on one frame)
            offset = None
            if track.raw_name is not None:
                same = np.flatnonzero((motion.bones["frame"] == frame)
                                      & (motion.bones["name"] == np.bytes_(track.raw_name)))
                if same.size:
                    offset = 30 + len(motion.model_name_raw) + 4 + int(same[-1]) * motion.bones.dtype.itemsize
            raise VmdFormatError(f"the key of bone {track.name!r} on frame {frame} holds a non-finite or absurd "
                                 "location/rotation; the file is damaged: fix or delete that key",
                                 path=motion.path, section="bone keys", offset=offset)


def _bake_chunk(rig: SourceRig, rig_tracks, frames: np.ndarray, ik_on: dict, joints: bool = True
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """Pose (t, 79) and joints (t, J, 3) of one chunk of frames (when not ``joints``, the IK chains'
    goals (t, C, 3) instead: then only the heads the pose and IK read are computed, :func:`_pose_heads`).

    Samples bone-major, ``(Jr, t, ...)``; the kinematics work component-major, ``(4, Jr, t)``
    rotations and ``(3, Jr, t)`` positions, each component of each bone contiguous
    (:func:`.quat.multiply_cm`: the same formulas, so the same bits).
    """
    from . import curves

    src = rig.rig
    loc, rot = curves.sample_tracks_cm(rig_tracks, frames, located=rig.movable)   # (3, Jr, t), (4, Jr, t)
    for j, axis in rig.twist_axes:
        rot[:, j] = _twist_about(rot[:, j], axis)
    for j, source in rig.cancels:
        rot[:, j] = quat.conjugate_cm(rot[:, source])
    pos = np.empty_like(loc)
    wrot = np.empty_like(rot)
    heads = None if joints else _pose_heads(rig)
    _forward(src, rot, loc, pos, wrot, _bones_before_ik(src, ik_on), slice(None), heads)
    for group in _chain_groups(src):
        work = []
        for chain in group:
            on = ik_on[chain.ik_bone]
            if on.all():
                work.append((chain, slice(None)))
            elif on.any():
                work.append((chain, np.flatnonzero(on)))
        if work:
            _solve_chains(src, work, rot, loc, pos, wrot, heads)
    skel = rig.pose_skeleton
    out = np.empty((frames.shape[0], POSE_DIM))
    anchor = "下半身" if skel.has("下半身") else POSE_POSITION_BONE
    a = skel.index(anchor)
    out[:, :3] = pos[:, rig.rig_index[a]].T - skel.rest_heads[a]
    if joints:
        joint_heads = pos[:, rig.rig_index].transpose(2, 1, 0)
    else:                        # (the goals are among the heads computed)
        joint_heads = pos[:, [rig.rig_index[skel.index(c.ik_bone)] for c in skel.ik_chains]].transpose(2, 1, 0)
    del loc, rot, pos     # done with: the rotations' temporaries below reuse their memory
    own, parent, relative = rig.pose_rotation_plan
    q = wrot[:, own]                                             # (4, 19, t), all pose bones at once
    q[:, relative] = quat.multiply_cm(quat.conjugate_cm(wrot[:, parent]), q[:, relative])
    out[:, 3:] = q.transpose(2, 1, 0).reshape(frames.shape[0], -1)
    return out, joint_heads


def _bones_before_ik(skel: Skeleton, ik_on: dict) -> np.ndarray:
    """The bones (parents first) whose FK comes before the IK: all but those below the root link
    of a chain that is on at every frame (the IK starts from the root's head and the keyed local
    rotations, and recomputes everything below the root, :func:`_solve_chains`), unless a chain
    above is off on some frame."""
    skipped = np.zeros(skel.num_bones, dtype=bool)
    subtrees = {c.ik_bone: _descendants(skel, _chain_bones(skel, c)[0][0]) for c in skel.ik_chains}
    for chain in skel.ik_chains:
        root = _chain_bones(skel, chain)[0][0]
        if all(ik_on[other.ik_bone].all() for other in skel.ik_chains if root in subtrees[other.ik_bone]):
            skipped[subtrees[chain.ik_bone][1:]] = True       # (the root itself is computed)
    return np.flatnonzero(~skipped)


def _forward(skel: Skeleton, rot, loc, pos, wrot, bones, sel, positioned=None) -> None:
    """Forward kinematics of ``bones`` (parents first) on frames ``sel``, component-major arrays in place.

    ``rot (4, Jr, t)`` and ``loc (3, Jr, t)`` local transforms; ``pos (3, Jr, t)``, ``wrot (4, Jr, t)``
    the world heads and rotations (MMD's rule, as :meth:`.skeleton.Skeleton.forward_kinematics`).
    The bones are composed a hierarchy level at a time (every bone of a level in one step).
    ``positioned (Jr,)`` bool: the bones whose heads are computed (all when None; a bone's
    parent must be among them); the others' ``pos`` is left as it was.
    """
    heads = skel.rest_heads
    for level in _levels(skel, bones):
        p = skel.parents[level]
        placed = level if positioned is None else level[positioned[level]]
        pp = skel.parents[placed]
        if isinstance(sel, slice):
            at, pat, wat, wpat = (slice(None), placed, sel), (slice(None), pp, sel), (slice(None), level, sel), \
                (slice(None), p, sel)
        else:
            at, pat = (slice(None),) + np.ix_(placed, sel), (slice(None),) + np.ix_(pp, sel)
            wat, wpat = (slice(None),) + np.ix_(level, sel), (slice(None),) + np.ix_(p, sel)
        if p[0] < 0:                                   # roots (a level holds roots only or none)
            pos[at] = heads[placed].T[:, :, None] + loc[at]
            wrot[wat] = rot[wat]
            continue
        if placed.shape[0]:
            pos[at] = pos[pat] + quat.rotate_cm(wrot[pat], (heads[placed] - heads[pp]).T[:, :, None] + loc[at])
        wrot[wat] = quat.multiply_cm(wrot[wpat], rot[wat])


_POSE_HEADS: dict = {}


def _pose_heads(rig: SourceRig) -> np.ndarray:
    """(Jr,) bool: the source rig's bones whose heads the pose needs: the IK chains' links,
    effectors and goals, the pose's anchor (下半身, else the centre) and their ancestors."""
    key = id(rig)
    if key not in _POSE_HEADS:
        src, skel = rig.rig, rig.pose_skeleton
        wanted = [rig.rig_index[skel.index("下半身" if skel.has("下半身") else POSE_POSITION_BONE)]]
        for chain in src.ik_chains:
            links, effector, goal = _chain_bones(src, chain)
            wanted += links + [effector, goal]
        mask = np.zeros(src.num_bones, dtype=bool)
        for j in wanted:
            while j >= 0 and not mask[j]:
                mask[j] = True
                j = int(src.parents[j])
        _POSE_HEADS[key] = (rig, mask)
    return _POSE_HEADS[key][1]


def _levels(skel: Skeleton, bones) -> list:
    """``bones`` (parents first) as arrays of bones at the same depth below the roots or the
    first bones given, shallowest first; roots are a level of their own."""
    bones = [int(j) for j in bones]
    depth: dict = {}
    for j in bones:
        p = int(skel.parents[j])
        depth[j] = -1 if p < 0 else depth.get(p, -1) + 1
    by_depth: dict = {}
    for j in bones:
        by_depth.setdefault(depth[j], []).append(j)
    return [np.array(by_depth[d], dtype=np.int64) for d in sorted(by_depth)]


def _twist_about(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The twist about unit ``axis (3,)`` of component-major rotations ``q (4, t)`` (swing-twist
    decomposition)."""
    # (not @: BLAS threads, slow when busy; on (t, 4) rows, as einsum sums them for the same bits)
    along = np.einsum("ij,j->i", np.ascontiguousarray(q.T)[:, :3], axis)
    return quat.normalize_cm(np.stack([along * axis[0], along * axis[1], along * axis[2], q[3]]))


def _descendants(skel: Skeleton, root: int) -> np.ndarray:
    """Indices of ``root`` and every bone below it, parents first."""
    inside = np.zeros(skel.num_bones, dtype=bool)
    inside[root] = True
    for j in range(root + 1, skel.num_bones):
        p = skel.parents[j]
        if p >= 0 and inside[p]:
            inside[j] = True
    return np.flatnonzero(inside)


def _chain_groups(skel: Skeleton) -> list:
    """The IK chains in order, grouped so that each group's chains can be solved together: the
    same number of links, knees in the same places, loop count and angle limit, and no chain's
    bones below another's root (the left and right legs; the left and right toes)."""
    groups: list = []
    for chain in skel.ik_chains:
        last = groups[-1] if groups else None
        if last is not None and all(_can_share(skel, other, chain) for other in last):
            last.append(chain)
        else:
            groups.append([chain])
    return groups


def _chain_bones(skel: Skeleton, chain) -> tuple[list, int, int]:
    """(links root first, effector, goal bone) indices of an IK chain."""
    links = [skel.index(n) for n in reversed(chain.chain)]
    return links, skel.index(chain.target), skel.index(chain.ik_bone)


def _can_share(skel: Skeleton, a, b) -> bool:
    la, ea, ga = _chain_bones(skel, a)
    lb, eb, gb = _chain_bones(skel, b)
    if (len(la) != len(lb) or a.iterations != b.iterations or a.max_angle_per_step_rad != b.max_angle_per_step_rad
            or [n in a.knee_links for n in reversed(a.chain)] != [n in b.knee_links for n in reversed(b.chain)]):
        return False
    used_a = set(la) | {ea, ga, int(skel.parents[la[0]])}
    used_b = set(lb) | {eb, gb, int(skel.parents[lb[0]])}
    return not (used_b & set(_descendants(skel, la[0]).tolist()) or used_a & set(_descendants(skel, lb[0]).tolist()))


def _solve_chains(skel: Skeleton, work, rot, loc, pos, wrot, positioned=None) -> None:
    """Run IK chains of one :func:`_chain_groups` group, each on its frames ``sel`` (``work``: pairs
    (chain, slice or indices)), in one solve over all their frames; update the component-major
    arrays in place (the heads of the bones ``positioned``, all when None)."""
    heads = skel.rest_heads
    inputs = []
    for chain, sel in work:
        links, effector, goal_bone = _chain_bones(skel, chain)
        for a, b in zip(links, links[1:] + [effector]):
            if skel.parents[b] != a:
                raise ValueError(f"IK chain of {chain.ik_bone}: {skel.names[b]} does not hang from "
                                 f"{skel.names[a]}; only serial chains are supported")
        offsets = np.array([heads[b] - heads[a] for a, b in zip(links, links[1:] + [effector])])
        root = links[0]
        parent = skel.parents[root]
        n = pos[0, root, sel].shape[0]
        # component-major inputs of ik.solve_ccd_cm: root (3, n), parent (4, n), links (4, L, n),
        # offsets (3, L, n), goal (3, n)
        inputs.append((links, pos[:, root, sel], wrot[:, parent, sel] if parent >= 0 else quat.identity(n).T,
                       rot[:, links][:, :, sel], np.broadcast_to(offsets.T[:, :, None], (3, len(links), n)),
                       pos[:, goal_bone, sel]))
    chain = work[0][0]
    hinge = tuple(n in chain.knee_links for n in reversed(chain.chain))
    rotations, _ = ik.solve_ccd_cm(*(np.concatenate([x[i] for x in inputs], axis=-1) for i in range(1, 6)),
                                   iterations=chain.iterations, unit_angle=chain.max_angle_per_step_rad,
                                   hinge=hinge)
    start = 0
    for (_, sel), (links, root_head, *_) in zip(work, inputs):
        n = root_head.shape[-1]
        for i, j in enumerate(links):
            rot[:, j, sel] = rotations[:, i, start:start + n]
        start += n
        _forward(skel, rot, loc, pos, wrot, _descendants(skel, links[0]), sel, positioned)


class _SignContinuity:
    """Flips quaternion signs of consecutive pose chunks (in time order) in place.

    The result is what :func:`.quat.make_continuous` gives on the whole sequence after
    flipping each bone so that w >= 0 on the earliest frame: signs continuous in time, the
    earliest frame's w >= 0.  Only the last quaternions and the running flip count are kept.
    """

    def __init__(self):
        self.last = None          # (19, 4) the previous chunk's last quaternions, as baked
        self.sign = None          # (19,) sign of the previous chunk's last output quaternions

    def apply(self, pose: np.ndarray) -> None:
        """Flip the quaternions of ``pose (t, 79)`` (the chunk after the previous one) in place."""
        if pose.shape[0] == 0:
            return
        q = pose[:, 3:].reshape(-1, len(POSE_ROTATION_BONES), 4)
        if self.last is None:
            previous = q[:1]
            start = np.where(q[0, :, 3] < 0.0, -1.0, 1.0)
        else:
            previous = self.last[None]
            start = self.sign
        d = np.einsum("tbi,tbi->tb", q, np.concatenate([previous, q[:-1]], axis=0))    # (t, 19)
        flips = np.cumsum(d < 0.0, axis=0)
        sign = start * np.where(flips % 2 == 1, -1.0, 1.0)
        self.last = q[-1].copy()
        self.sign = sign[-1].copy()
        # (sign repeated per component: the same products, faster than broadcasting (t, 19, 1))
        pose[:, 3:] = (q * np.repeat(sign, 4, axis=-1).reshape(q.shape)).reshape(pose.shape[0], -1)


# ---------------------------------------------------------------------------- output

def save_baked(path, baked: BakedMotion) -> None:
    """Write ``baked`` as a compressed .npz, atomically (no pickled objects).

    Arrays: ``pose`` (T, 79) float32, ``joints`` (T, J, 3) float32, ``joint_names``
    (J,) unicode, ``fps`` () float64, ``frames`` (T,) float64 VMD frame numbers.
    """
    savez_atomic(path, {"pose": np.asarray(baked.pose, dtype=np.float32),
                        "joints": np.asarray(baked.joints, dtype=np.float32),
                        "joint_names": np.array(baked.joint_names, dtype=str), "fps": np.float64(baked.fps),
                        "frames": np.asarray(baked.frames, dtype=np.float64)}, compress=True)
