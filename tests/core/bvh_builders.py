# SPDX-License-Identifier: GPL-3.0-or-later
"""BVH files built in test code, with motions whose standard-skeleton poses are known.

Captures are built from the standard skeleton's own geometry (MMD units × ``unit``
metres, z mirrored: BVH is right-handed, facing +Z), in two namings:

- ``"mmd"``: the standard hierarchy itself (root センター with 上半身 and 下半身
  under it, Japanese names): a known 79-d pose maps onto it exactly, so the
  converter must give that pose back;
- ``"poser"``: the Poser / Second Life names of the shared CMU takes (root ``hip``
  at 下半身's head, ``abdomen``, ``chest``, ``lCollar``, ``lShldr``, ...).

A rest may be the standard's A-pose or a T-pose (arm chains raised to horizontal);
the same world motion is then written for either rest.  Euler angles come from
scipy (intrinsic, the written order), independent of the reader under test.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from machinedancing.core.motion.skeleton import POSE_ROTATION_BONES, STANDARD

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
POSER_NAMES = {"下半身": "hip", "上半身": "abdomen", "上半身2": "chest", "首": "neck", "頭": "head",
               "左肩": "lCollar", "左腕": "lShldr", "左ひじ": "lForeArm", "左手首": "lHand",
               "右肩": "rCollar", "右腕": "rShldr", "右ひじ": "rForeArm", "右手首": "rHand",
               "左足": "lThigh", "左ひざ": "lShin", "左足首": "lFoot", "右足": "rThigh", "右ひざ": "rShin",
               "右足首": "rFoot"}
_MMD_BONES = ("センター",) + POSE_ROTATION_BONES
_END_SITES = {"頭": (0.0, 1.7, 0.0), "左手首": None, "右手首": None, "左足首": "toe", "右足首": "toe"}


@dataclass
class CaptureSkeleton:
    """A BVH skeleton: joints in file order (parents first), each a standard role.

    Attributes:
        roles: J roles (standard bone names) in file order.
        names: J joint names.
        parents: (J,) parent index, -1 for the root.
        offsets: (J, 3) rest offsets, BVH coordinates (metres).
        end_sites: J End Site offsets or None.
        rest_world: (J, 4) each joint's world rotation taking the standard-geometry rest
            onto this skeleton's rest (identity for the A-pose), BVH frame.
        orders: J Euler orders ("ZXY" ...), root positions first unless ``root_rotation_first``.
    """

    roles: list
    names: list
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: list
    rest_world: np.ndarray
    orders: list = field(default_factory=list)
    root_rotation_first: bool = False


def mirror_positions(p):
    out = np.array(p, dtype=float, copy=True)
    out[..., 2] *= -1.0
    return out


def mirror_quaternions(q):
    out = np.array(q, dtype=float, copy=True)
    out[..., :2] *= -1.0
    return out


def _hierarchy(naming: str) -> tuple[list, list]:
    """(roles in file order, parent role of each) of a capture naming."""
    if naming == "mmd":
        roles = list(_MMD_BONES)
        parents = [None if r == "センター" else STANDARD.names[STANDARD.parents[STANDARD.index(r)]] for r in roles]
        return roles, parents
    order = ["下半身", "上半身", "上半身2", "首", "頭", "左肩", "左腕", "左ひじ", "左手首", "右肩", "右腕", "右ひじ",
             "右手首", "左足", "左ひざ", "左足首", "右足", "右ひざ", "右足首"]
    parents = [None, "下半身", "上半身", "上半身2", "首", "上半身2", "左肩", "左腕", "左ひじ", "上半身2", "右肩", "右腕",
               "右ひじ", "下半身", "左足", "左ひざ", "下半身", "右足", "右ひざ"]
    return order, parents


def _end_site(role: str) -> np.ndarray | None:
    h = STANDARD.rest_heads
    if role == "頭":
        return np.array([0.0, 1.7, 0.0])
    if role.endswith("手首"):
        wrist, elbow = h[STANDARD.index(role)], h[STANDARD.index(role[0] + "ひじ")]
        return 0.45 * (wrist - elbow)
    if role.endswith("足首"):
        return h[STANDARD.index(role[0] + "つま先")] - h[STANDARD.index(role)]
    return None


def t_pose_rotations() -> dict:
    """Rest rotations (BVH frame) raising each arm chain to horizontal: role -> local rotation."""
    out = {}
    h = mirror_positions(STANDARD.rest_heads)
    for side, sign in (("左", 1.0), ("右", -1.0)):
        collar = h[STANDARD.index(side + "腕")] - h[STANDARD.index(side + "肩")]
        arm = h[STANDARD.index(side + "ひじ")] - h[STANDARD.index(side + "腕")]
        a = np.arctan2(-collar[1], abs(collar[0])) * sign
        b = np.arctan2(-arm[1], abs(arm[0])) * sign - a
        out[side + "肩"] = Rotation.from_euler("z", a)      # collar to horizontal
        out[side + "腕"] = Rotation.from_euler("z", b)      # the arm too (relative to the collar)
    return out


def build_skeleton(naming: str = "poser", rest: str = "A", unit: float = 0.08, seed: int = 0,
                   root_offset=(0.0, 0.0, 0.0), root_rotation_first: bool = False) -> CaptureSkeleton:
    """A capture skeleton on the standard geometry (see the module docstring)."""
    roles, parent_roles = _hierarchy(naming)
    index = {r: i for i, r in enumerate(roles)}
    heads = mirror_positions(STANDARD.rest_heads) * unit
    local_rest = t_pose_rotations() if rest == "T" else {}
    J = len(roles)
    rest_world = [Rotation.identity()] * J
    pos = np.zeros((J, 3))
    offsets = np.zeros((J, 3))
    ends = []
    for j, (role, parent) in enumerate(zip(roles, parent_roles)):
        head = heads[STANDARD.index(role)]
        if parent is None:
            pos[j] = head + np.asarray(root_offset, dtype=float)
            offsets[j] = pos[j]
            rest_world[j] = local_rest.get(role, Rotation.identity())
        else:
            p = index[parent]
            pos[j] = pos[p] + rest_world[p].apply(head - heads[STANDARD.index(parent)])
            offsets[j] = pos[j] - pos[p]
            rest_world[j] = rest_world[p] * local_rest.get(role, Rotation.identity())
        end = _end_site(role)
        ends.append(None if end is None else rest_world[j].apply(mirror_positions(end) * unit))
    rng = np.random.default_rng(seed)
    orders = [ORDERS[(k + int(rng.integers(6))) % 6] for k in range(J)]
    names = roles if naming == "mmd" else [POSER_NAMES[r] for r in roles]
    return CaptureSkeleton(roles, names, np.array([index[p] if p else -1 for p in parent_roles]), offsets, ends,
                           np.array([r.as_quat() for r in rest_world]), orders, root_rotation_first)


def smooth_pose(T: int, seed: int = 0, amplitude: float = 0.7) -> np.ndarray:
    """(T, 79) a smooth random standard pose (centre offset in MMD units, 19 quaternions)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    pose = np.zeros((T, 79))
    pose[:, :3] = np.stack([np.sin(2 * np.pi * rng.uniform(0.2, 0.8) * t + rng.uniform(0, 6)) for _ in range(3)],
                           axis=1) * np.array([2.0, 0.6, 1.5])
    for k in range(19):
        axis = rng.normal(size=3)
        ang = amplitude * np.sin(2 * np.pi * rng.uniform(0.2, 1.2) * t + rng.uniform(0, 6))
        pose[:, 3 + 4 * k:7 + 4 * k] = Rotation.from_rotvec(np.outer(ang, axis / np.linalg.norm(axis))).as_quat()
    return pose


def standard_world(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (T, 26, 4) and heads (T, 26, 3) of standard poses, by scipy composition."""
    T = pose.shape[0]
    rot = np.zeros((T, STANDARD.num_bones, 4))
    pos = np.zeros((T, STANDARD.num_bones, 3))
    local = {n: pose[:, 3 + 4 * k:7 + 4 * k] for k, n in enumerate(POSE_ROTATION_BONES)}
    offs = STANDARD.offsets()
    for j, name in enumerate(STANDARD.names):
        q = Rotation.from_quat(local[name]) if name in local else Rotation.from_quat(np.tile([0, 0, 0, 1.0], (T, 1)))
        p = STANDARD.parents[j]
        t = offs[j] + (pose[:, :3] if name == "センター" else 0.0)
        if p < 0:
            pos[:, j] = t
            rot[:, j] = q.as_quat()
        else:
            parent = Rotation.from_quat(rot[:, p])
            pos[:, j] = pos[:, p] + parent.apply(t)
            rot[:, j] = (parent * q).as_quat()
    return rot, pos


def capture_motion(skel: CaptureSkeleton, pose: np.ndarray, unit: float = 0.08) -> dict:
    """The BVH channel values of the standard poses' world motion on ``skel``.

    Each joint's world rotation is the standard bone's (mirrored into BVH axes) times the
    inverse of its rest world rotation, so rest-posed (T-pose) chains move the same way;
    the root's position is where the standard skeleton puts that joint.

    Returns:
        dict: ``values`` (T, C) channel values, ``world_rot`` (T, J, 4) and ``world_pos``
        (T, J, 3) of the capture joints (BVH frame), ``channels`` per joint.
    """
    world_std, heads_std = standard_world(pose)
    T, J = pose.shape[0], len(skel.roles)
    wrot = np.zeros((T, J, 4))
    for j, role in enumerate(skel.roles):
        g = Rotation.from_quat(mirror_quaternions(world_std[:, STANDARD.index(role)]))
        wrot[:, j] = (g * Rotation.from_quat(skel.rest_world[j]).inv()).as_quat()
    columns, channels = [], []
    for j, role in enumerate(skel.roles):
        p = skel.parents[j]
        g = Rotation.from_quat(wrot[:, j])
        local = g if p < 0 else Rotation.from_quat(wrot[:, p]).inv() * g
        order = skel.orders[j]
        angles = local.as_euler(order, degrees=True)
        rot_names = [f"{a}rotation" for a in order]
        if p < 0:
            root = mirror_positions(heads_std[:, STANDARD.index(role)]) * unit
            pos_names = ["Xposition", "Yposition", "Zposition"]
            if skel.root_rotation_first:
                channels.append(rot_names + pos_names)
                columns += [angles[:, k] for k in range(3)] + [root[:, k] for k in range(3)]
            else:
                channels.append(pos_names + rot_names)
                columns += [root[:, k] for k in range(3)] + [angles[:, k] for k in range(3)]
        else:
            channels.append(rot_names)
            columns += [angles[:, k] for k in range(3)]
    wpos = np.zeros((T, J, 3))
    for j in range(J):
        p = skel.parents[j]
        if p < 0:
            wpos[:, j] = mirror_positions(heads_std[:, STANDARD.index(skel.roles[j])]) * unit
        else:
            wpos[:, j] = wpos[:, p] + Rotation.from_quat(wrot[:, p]).apply(skel.offsets[j])
    return {"values": np.stack(columns, axis=1), "world_rot": wrot, "world_pos": wpos, "channels": channels}


def bvh_text(names, parents, offsets, channels, end_sites, values: np.ndarray, frame_time: float,
             *, decimals: int = 9) -> str:
    """The text of a BVH file (tabs, one frame per line).

    ``values`` columns are in joint-index order; the file is written depth first, so the
    columns are reordered to the written order of the joints.
    """
    out = ["HIERARCHY"]
    children = {j: [k for k in range(len(names)) if parents[k] == j] for j in range(len(names))}
    starts = np.concatenate([[0], np.cumsum([len(c) for c in channels])])
    written: list[int] = []

    def write(j: int, depth: int) -> None:
        written.append(j)
        tab = "\t" * depth
        out.append(f"{tab}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}")
        out.append(f"{tab}{{")
        out.append(f"{tab}\tOFFSET " + " ".join(f"{v:.{decimals}f}" for v in offsets[j]))
        out.append(f"{tab}\tCHANNELS {len(channels[j])}" + "".join(f" {c}" for c in channels[j]))
        for k in children[j]:
            write(k, depth + 1)
        if end_sites[j] is not None:
            out.append(f"{tab}\tEnd Site")
            out.append(f"{tab}\t{{")
            out.append(f"{tab}\t\tOFFSET " + " ".join(f"{v:.{decimals}f}" for v in end_sites[j]))
            out.append(f"{tab}\t}}")
        out.append(f"{tab}}}")

    for j in range(len(names)):
        if parents[j] < 0:
            write(j, 0)
    columns = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in written]).astype(int)
    out += ["MOTION", f"Frames: {values.shape[0]}", f"Frame Time: {frame_time:.8f}"]
    out += [" ".join(f"{v:.{decimals}f}" for v in row) for row in values[:, columns]]
    return "\n".join(out) + "\n"


def capture_bvh(skel: CaptureSkeleton, pose: np.ndarray, unit: float = 0.08, frame_time: float = 1 / 30.0):
    """(BVH text, capture_motion dict) of standard poses on ``skel``."""
    motion = capture_motion(skel, pose, unit)
    text = bvh_text(skel.names, skel.parents, skel.offsets, motion["channels"], skel.end_sites,
                    motion["values"], frame_time)
    return text, motion


def write_capture(path, *, rest: str = "T", seed: int = 0, frames: int = 60, frame_time: float = 1 / 60):
    """Write a Poser-named capture of a smooth random standard dance to ``path``; returns ``path``."""
    text, _ = capture_bvh(build_skeleton("poser", rest, seed=seed), smooth_pose(frames, seed=seed),
                          frame_time=frame_time)
    path.write_text(text, encoding="utf-8")
    return path


def small_bvh(frames: int = 3) -> str:
    """A tiny valid BVH: a root with 6 channels, one joint, an End Site, ``frames`` frames."""
    values = np.arange(frames * 9, dtype=float).reshape(frames, 9) * 0.5
    return bvh_text(["root", "child"], np.array([-1, 0]), np.array([[0.0, 1.0, 0.0], [0.0, 0.5, 0.0]]),
                    [["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"],
                     ["Zrotation", "Xrotation", "Yrotation"]], [None, np.array([0.0, 0.3, 0.0])], values,
                    1 / 30.0, decimals=4)
