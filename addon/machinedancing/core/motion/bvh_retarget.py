# SPDX-License-Identifier: GPL-3.0-or-later
"""A BVH capture as the standard MMD skeleton's 79-d poses, at any time.

1. **Joints -> roles**: the capture's joint names are matched to the 20 pose
   roles by :func:`.bone_map.auto_map` over :data:`.bone_map.BVH_FAMILIES`
   (Poser / Second Life, CMU ASF, Mixamo, Rokoko, Blender's meta-rig, MMD...), or
   given by a joint map file (``--map``).  A capture with one spine joint named
   like a chest drives 上半身 with it.
2. **Axes**: BVH is right-handed; MMD's raw numbers are left-handed, so the
   capture is mirrored (z -> -z) and then turned by the axis-aligned rotation (one
   of the 24) nearest to the one matching its rest body frame to the standard
   skeleton's (:func:`.retarget.body_rotation`: up = legs -> head, left = right ->
   left): Y-up or Z-up, facing any axis, its world stays upright however its
   rest posture leans.
3. **Rotations** (:mod:`.retarget`, shared with the Blender side): each role takes
   its joint's world rotation from the capture's rest (the rest is every channel
   at zero, so a T-pose, an A-pose or any other rest), through the fixed rest
   alignment A that carries the capture bone's rest direction (its joint -> the
   joint of the next mapped role, e.g. shoulder -> elbow; for hands, feet: the
   mean of the joint's children / End Site) onto the standard bone's.  Where
   unmapped joints lie between a role and its next role (CMU's upperneck, Mixamo's
   Spine1), the swing is corrected so that the standard bone points exactly along
   the capture's joint -> joint line; the twist stays the joint's.  頭 and
   下半身 keep the joint's own rotation (no alignment).
4. **Body frame**: 下半身 then turns by the shortest rotation that lays the
   standard hip line (left -> right hip) along the capture's, and 上半身 /
   上半身2 by the one that puts the standard neck on the capture's line from the
   hips' midpoint to its neck: the body's own frame (hips, lean) is the capture's,
   whatever the two skeletons' proportions (the spine joints' directions give way
   by a few degrees; limbs and head keep theirs exactly).
5. **Centre**: the point between the hip joints follows the capture's, scaled by
   the ratio of leg lengths (standard thigh + shin over the capture's), its height
   offset once for the take so that the lower ankle (knee when the capture maps
   no ankles) is, at the median frame, where the capture's is: the capture's floor
   contact height (the 1st percentile of its lower ankle over the take, so a glitch
   frame does not decide) becomes the standard rest ankle height.  Where the two
   legs' different thigh / shin proportions would still put the lower foot more
   than :data:`FOOT_TOLERANCE` above or below the capture's (a deep crouch), the
   body is raised or lowered by the excess: the feet meet the floor where the
   capture's do, the hips keep the capture's path elsewhere (translations only:
   no direction changes).

Arrays: T samples, J joints of the capture; quaternions x, y, z, w.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .bone_map import (BVH_FAMILIES, BoneMap, BoneMapFile, BoneMappingError, apply_bone_map_file, auto_map,
                       read_bone_map_file)
from .bvh import BvhMotion, read_bvh
from .retarget import (BODY_FRAME_ROLES, body_rotation, pose_from_world_rotations, rest_alignment,
                       standard_leg_length, standard_rest_directions)
from .skeleton import POSE_ROTATION_BONES, STANDARD, pose_rotation_slice

__all__ = ["MAP_FIX", "FLOOR_PERCENTILE", "FOOT_TOLERANCE", "CaptureRetarget", "map_capture_joints", "load_capture",
           "bvh_poses", "sample_times"]

#: What to do when the joints cannot be mapped.
MAP_FIX = ("give a joint map file (--map MAP.toml on the command line, Joint map in Blender's import options; "
           "see the README's 'Motion capture' section)")
#: Percentile of the per-frame lower ankle height taken as the capture's floor contact.
FLOOR_PERCENTILE = 1.0
#: Largest height (MMD units) by which the standard lower foot may leave the capture's before the
#: body is moved to keep it there.
FOOT_TOLERANCE = 0.1
#: Samples posed at once (memory: about 2 KB per sample and joint).
_CHUNK = 8192

#: For each role, the roles whose joint gives its direction (the first one mapped).
_DIRECTION_CHILDREN = {"上半身": ("上半身2", "首", "頭"), "上半身2": ("首", "頭"), "首": ("頭",)}
for _s in "左右":
    _DIRECTION_CHILDREN.update({_s + "肩": (_s + "腕",), _s + "腕": (_s + "ひじ",), _s + "ひじ": (_s + "手首",),
                                _s + "足": (_s + "ひざ",), _s + "ひざ": (_s + "足首",)})
#: Roles that keep their joint's own rotation (no rest alignment).
_UNALIGNED = ("センター", "下半身", "頭")
_MIDHIP_ROLES = ("左足", "右足")


def _axis_rotations() -> np.ndarray:
    """(24, 3, 3) the rotations that permute and flip the coordinate axes."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[list(range(3)), list(perm)] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.array(out)


def nearest_axis_rotation(q: np.ndarray) -> np.ndarray:
    """(4,) the axis-aligned rotation (of the 24) nearest to the rotation ``q (4,)``."""
    candidates = _axis_rotations()
    m = quat.to_matrix(q)
    best = candidates[int(np.argmax(np.einsum("kij,ij->k", candidates, m)))]
    return quat.from_matrix(best)


def _mirror_positions(p: np.ndarray) -> np.ndarray:
    """Right-handed BVH positions (..., 3) -> the left-handed raw convention of MMD: z -> -z."""
    out = np.array(p, dtype=float, copy=True)
    out[..., 2] *= -1.0
    return out


def _mirror_quaternions(q: np.ndarray) -> np.ndarray:
    """The rotations (..., 4) under the z -> -z reflection: (x, y, z, w) -> (-x, -y, z, w)."""
    out = np.array(q, dtype=float, copy=True)
    out[..., :2] *= -1.0
    return out


def map_capture_joints(motion: BvhMotion, joint_map=None) -> BoneMap:
    """The capture's joint for each standard role.

    Args:
        motion: the capture.
        joint_map: a joint map file path, a :class:`.bone_map.BoneMapFile`, or None (names only).

    Raises:
        BoneMappingError: required roles not found, or a map file that does not fit.
    """
    where = str(motion.path) if motion.path is not None else "the capture"
    if joint_map is None:
        bone_map = auto_map(motion.names, BVH_FAMILIES)
    else:
        map_file = joint_map if isinstance(joint_map, BoneMapFile) else read_bone_map_file(joint_map)
        bone_map = apply_bone_map_file(motion.names, map_file, BVH_FAMILIES)
    bones = dict(bone_map.bones)
    if "上半身" not in bones and "上半身2" in bones:        # one spine joint, named like a chest
        bones["上半身"] = bones.pop("上半身2")
    bone_map = BoneMap({r: bones[r] for r in bone_map.bones.keys() | bones.keys() if r in bones}, bone_map.family)
    bone_map.check(where, fix=MAP_FIX)
    return bone_map


def _check_rest_body(points: dict, where: str) -> None:
    """Refuse a rest pose without a body frame: the head on the hips, or left and right in one place."""
    up = points["頭"] - 0.5 * (points["左足"] + points["右足"])
    left = points["左足"] - points["右足"] + points["左腕"] - points["右腕"]
    size = float(np.linalg.norm(up))
    across = float(np.linalg.norm(left - np.dot(left, up) / max(size, 1e-300) ** 2 * up))
    if not (size > 1e-9 and across > 1e-6 * size):
        raise BoneMappingError(f"{where}: the rest pose has no upright body (the head on the hips, or the left "
                               f"and right hips and arms in one place), so its front cannot be found; check the "
                               f"file's OFFSET lines, or {MAP_FIX}")


def _is_below(motion: BvhMotion, child: int, ancestor: int) -> bool:
    j = int(motion.parents[child])
    while j >= 0:
        if j == ancestor:
            return True
        j = int(motion.parents[j])
    return False


class CaptureRetarget:
    """A BVH capture on the standard skeleton: :meth:`poses_at` gives its 79-d poses at any times.

    Attributes:
        motion: the capture.
        bone_map: role -> joint name.
        scale: MMD units per capture unit (standard leg length / the capture's).
        foot_roles: the two leg joints whose lower one is kept on the capture's (ankles, else knees).
        floor: the capture's floor contact height of that joint (standard axes, capture units).
        hips_height: MMD units added to the scaled hips' height (see the module docstring).
    """

    def __init__(self, motion: BvhMotion, bone_map: BoneMap | None = None):
        self.motion = motion
        self.bone_map = bone_map if bone_map is not None else map_capture_joints(motion)
        self.joint = {role: motion.index(name) for role, name in self.bone_map.bones.items()}
        where = str(motion.path) if motion.path is not None else "the capture"
        rest = _mirror_positions(motion.rest_positions())
        std_heads = STANDARD.rest_heads
        capture_pts = {r: rest[self.joint[r]] for r in BODY_FRAME_ROLES}
        standard_pts = {r: std_heads[STANDARD.index(r)] for r in BODY_FRAME_ROLES}
        _check_rest_body(capture_pts, where)
        # capture (mirrored) axes -> the standard's: the inverse of standard -> capture
        self.to_standard = nearest_axis_rotation(quat.conjugate(body_rotation(capture_pts, standard_pts)))
        rest_std = quat.rotate(self.to_standard, rest)
        leaf = quat.rotate(self.to_standard, self._leaf_offsets())
        std_dirs = standard_rest_directions()
        self.align: dict[str, np.ndarray] = {}
        self.direction: dict[str, tuple[int, np.ndarray]] = {}   # role -> (joint giving it, standard dir)
        for role, j in self.joint.items():
            child_role = next((c for c in _DIRECTION_CHILDREN.get(role, ()) if c in self.joint), None)
            if role in _UNALIGNED:
                self.align[role] = quat.identity()
                continue
            if child_role is not None:
                c = self.joint[child_role]
                if not _is_below(motion, c, j):
                    raise BoneMappingError(
                        f"{where}: joint {motion.names[c]!r} ({child_role}) is not below {motion.names[j]!r} "
                        f"({role}) in the hierarchy; {MAP_FIX}")
                own = rest_std[c] - rest_std[j]
                target = std_heads[STANDARD.index(child_role)] - std_heads[STANDARD.index(role)]
            else:
                own, target = leaf[j], std_dirs[STANDARD.index(role)]
            self.align[role] = rest_alignment(role, own, target)
            if child_role is not None and not np.allclose(self.align[role], quat.identity()):
                self.direction[role] = (c, target)
        self.scale = standard_leg_length() / self._capture_leg_length(rest_std, where)
        self.foot_roles = ("左足首", "右足首") if {"左足首", "右足首"} <= set(self.joint) else ("左ひざ", "右ひざ")
        self.floor, self.hips_height = self._floor_height(), 0.0
        self.hips_height = self._hips_height()

    # ---- rest geometry
    def _leaf_offsets(self) -> np.ndarray:
        """(J, 3) each joint's mean child offset (children and End Site), mirrored; zero for none."""
        m = self.motion
        total = np.zeros((m.num_joints, 3))
        count = np.zeros(m.num_joints)
        for j, p in enumerate(m.parents):
            if p >= 0:
                total[p] += m.offsets[j]
                count[p] += 1
        has_end = np.isfinite(m.end_sites[:, 0])
        total[has_end] += m.end_sites[has_end]
        count[has_end] += 1
        mean = total / np.maximum(count, 1)[:, None]
        return _mirror_positions(mean)

    def _capture_leg_length(self, rest_std: np.ndarray, where: str) -> float:
        hip, knee = rest_std[self.joint["左足"]], rest_std[self.joint["左ひざ"]]
        thigh = float(np.linalg.norm(knee - hip))
        if "左足首" in self.joint:
            shin = float(np.linalg.norm(rest_std[self.joint["左足首"]] - knee))
        else:
            shin = thigh
        if thigh + shin < 1e-9:
            raise BoneMappingError(f"{where}: the left leg has no length at rest (hip, knee and ankle joints "
                                   f"in one place); {MAP_FIX}")
        return thigh + shin

    def _thinned_times(self) -> np.ndarray:
        """(K,) times of the capture's frames, thinned to about 30 a second."""
        m = self.motion
        stride = max(1, int(round(1.0 / (30.0 * m.frame_time))))
        return np.arange(0, m.num_frames, stride) * m.frame_time

    def _floor_height(self) -> float:
        """The capture's floor contact: the :data:`FLOOR_PERCENTILE` percentile of its lower foot
        joint's height over its frames, standard axes."""
        m = self.motion
        rows = m.values[np.rint(self._thinned_times() / m.frame_time).astype(np.int64)]
        positions, _ = m.forward_kinematics(*m.local_transforms(rows))
        heights = quat.rotate(self.to_standard, _mirror_positions(positions))[..., 1]
        lowest = heights[:, [self.joint[r] for r in self.foot_roles]].min(axis=1)
        return float(np.percentile(lowest, FLOOR_PERCENTILE))

    def _hips_height(self) -> float:
        """The height offset putting our lower foot where the capture's is at the median frame."""
        errors = np.concatenate([self._solve(chunk)[2] for chunk in np.array_split(
            self._thinned_times(), max(1, self.motion.num_frames // _CHUNK + 1))])
        return -float(np.median(errors))

    # ---- posing
    def poses_at(self, times) -> np.ndarray:
        """(T, 79) float64 standard-skeleton poses at ``times (T,)`` seconds from the capture's first frame.

        Between capture frames the joints' rotations are interpolated (normalised lerp);
        outside the capture its first / last frame holds.  Quaternion signs are continuous
        along ``times`` with w >= 0 on the first.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        if times.size == 0:
            return np.zeros((0, 3 + 4 * len(POSE_ROTATION_BONES)))
        pose = np.concatenate([self._poses(times[i:i + _CHUNK]) for i in range(0, times.size, _CHUNK)])
        for k in range(len(POSE_ROTATION_BONES)):
            cols = pose_rotation_slice(k)
            q = quat.make_continuous(pose[:, cols], axis=0)
            pose[:, cols] = q if q[0, 3] >= 0.0 else -q
        return pose

    def _poses(self, times: np.ndarray) -> np.ndarray:
        world, midhip, foot_error = self._solve(times)
        # move the body only by what the lower foot is off the capture's beyond the tolerance
        midhip[:, 1] -= np.sign(foot_error) * np.maximum(np.abs(foot_error) - FOOT_TOLERANCE, 0.0)
        h = STANDARD.rest_heads
        lower = h[STANDARD.index("下半身")]
        legs = 0.5 * (h[STANDARD.index("左足")] + h[STANDARD.index("右足")])
        midhip_at_rest_centre = lower + quat.rotate(world["下半身"], legs - lower)
        return pose_from_world_rotations(world, midhip - midhip_at_rest_centre)

    def _solve(self, times: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray]:
        """World rotations of the roles (role -> (T, 4)), the hips' midpoint (T, 3) in MMD units
        (scaled, with :attr:`hips_height`), and how far (T,) our lower foot then is above the
        capture's (scaled onto the rest foot height)."""
        m = self.motion
        local_rot, local_pos = m.sample(times)
        wpos, wrot = m.forward_kinematics(local_rot, local_pos)
        g = self.to_standard
        positions = quat.rotate(g, _mirror_positions(wpos))                            # (T, J, 3)
        rotations = quat.multiply(quat.multiply(g, _mirror_quaternions(wrot)), quat.conjugate(g))
        world = {}
        for role, j in self.joint.items():
            w = quat.multiply(rotations[:, j], quat.conjugate(self.align[role]))
            if role in self.direction:
                c, target = self.direction[role]
                w = quat.multiply(quat.rotation_between(quat.rotate(w, target), positions[:, c] - positions[:, j]), w)
            world[role] = w
        hips = [self.joint[r] for r in _MIDHIP_ROLES]
        midhip = 0.5 * (positions[:, hips[0]] + positions[:, hips[1]])
        _follow_body_frame(world, positions[:, hips[1]] - positions[:, hips[0]],
                           positions[:, self.joint.get("首", self.joint["頭"])] - midhip)
        midhip = midhip * self.scale
        midhip[:, 1] += self.hips_height
        capture_low = positions[:, [self.joint[r] for r in self.foot_roles], 1].min(axis=1)
        rest_foot = float(STANDARD.rest_heads[STANDARD.index(self.foot_roles[0]), 1])
        wanted = rest_foot + self.scale * (capture_low - self.floor)
        return world, midhip, midhip[:, 1] + _lower_foot_below_midhip(world, self.foot_roles) - wanted


def _lower_foot_below_midhip(world: dict, foot_roles: tuple[str, str]) -> np.ndarray:
    """(T,) height of the lower of the standard skeleton's two ``foot_roles`` joints (ankles or
    knees) relative to the point between its hips, from the world rotations (MMD units, < 0)."""
    h = STANDARD.rest_heads

    def head(n):
        return h[STANDARD.index(n)]

    legs = 0.5 * (head("左足") + head("右足"))
    heights = []
    for side in "左右":
        p = quat.rotate(world["下半身"], head(side + "足") - legs)
        p = p + quat.rotate(world[side + "足"], head(side + "ひざ") - head(side + "足"))
        if foot_roles[0].endswith("足首"):
            p = p + quat.rotate(world[side + "ひざ"], head(side + "足首") - head(side + "ひざ"))
        heights.append(p[:, 1])
    return np.minimum(heights[0], heights[1])


def _follow_body_frame(world: dict, hip_line: np.ndarray, lean: np.ndarray) -> None:
    """Turn 下半身 so the standard hip line lies along ``hip_line (T, 3)`` (left -> right hip), then
    上半身 and 上半身2 together about 上半身's head so the standard neck (頭 without 首) lies on the
    line from the hips' midpoint along ``lean (T, 3)``; in place on ``world`` (role -> (T, 4))."""
    h = STANDARD.rest_heads
    head = {n: h[STANDARD.index(n)] for n in ("下半身", "上半身", "上半身2", "首", "頭", "左足", "右足")}
    lower = world["下半身"]
    ours = quat.rotate(lower, head["右足"] - head["左足"])
    lower = world["下半身"] = quat.multiply(quat.rotation_between(ours, hip_line), lower)
    top = "首" if "首" in world else "頭"
    upper = world["上半身"]
    upper2 = world.get("上半身2", upper)
    # the waist (上半身's head) from the hips' midpoint, and the waist -> neck vector
    waist = head["上半身"] - head["下半身"] - quat.rotate(lower, 0.5 * (head["左足"] + head["右足"]) - head["下半身"])
    neck = quat.rotate(upper, head["上半身2"] - head["上半身"]) + quat.rotate(upper2, head[top] - head["上半身2"])
    u = lean / np.maximum(np.linalg.norm(lean, axis=-1, keepdims=True), 1e-12)
    # the point at distance |neck| from the waist on the ray midpoint + λ u (the farther root)
    au = np.sum(waist * u, axis=-1)
    disc = np.maximum(au ** 2 - np.sum(waist ** 2, axis=-1) + np.sum(neck ** 2, axis=-1), 0.0)
    target = (au + np.sqrt(disc))[:, None] * u - waist
    swing = quat.rotation_between(neck, target)
    world["上半身"] = quat.multiply(swing, upper)
    if "上半身2" in world:
        world["上半身2"] = quat.multiply(swing, upper2)


def load_capture(path, joint_map=None) -> CaptureRetarget:
    """Read a BVH file and map it onto the standard skeleton (see :class:`CaptureRetarget`).

    Raises:
        BvhFormatError: a malformed file; BoneMappingError: joints that do not map.
    """
    motion = read_bvh(path)
    return CaptureRetarget(motion, map_capture_joints(motion, joint_map))


def bvh_poses(capture: CaptureRetarget, times) -> np.ndarray:
    """(T, 79) float64 poses of a capture at ``times (T,)`` seconds (fractional, any order):
    the BVH counterpart of :func:`.bake.bake_poses` (training windows sample poses at grid times)."""
    return capture.poses_at(times)


def sample_times(capture: CaptureRetarget, fps: float) -> np.ndarray:
    """(T,) seconds i / fps covering the capture, from its first frame to its last.

    Raises:
        UserInputError: more samples than one bake makes (:data:`.bake.MAX_SAMPLES`).
    """
    from .bake import MAX_SAMPLES
    from ..errors import UserInputError

    duration = capture.motion.duration
    count = int(np.floor(duration * fps + 1e-9)) + 1
    if count > MAX_SAMPLES:
        raise UserInputError(f"{capture.motion.path or 'the capture'}: {duration / 3600.0:.1f} h at {fps:g} fps is "
                             f"{count} samples, more than one conversion makes ({MAX_SAMPLES}); give a lower "
                             f"--fps, or cut the capture into parts")
    return np.arange(count, dtype=float) / fps
