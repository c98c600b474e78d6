# SPDX-License-Identifier: GPL-3.0-or-later
"""The standard MMD humanoid skeleton, forward kinematics and the paper's 79-d pose layout.

Coordinates are MMD's own: left-handed, +Y up, the model faces -Z, lengths in
MMD units (about 8 cm each; the model is about 20 units tall).  Quaternions are
x, y, z, w (see :mod:`.quat`).  Applying ordinary rotation formulas to these raw
coordinates reproduces MMD's forward kinematics, so nothing here flips axes;
the Blender side converts to Blender's frame (x, z, y) when it writes keys.

The rest heads are those of the standard Ver2 model (copied from the project's
reference skeleton; twist bones collapsed: the elbow hangs from the arm and the
wrist from the elbow; 上半身2 is placed 40 % of the way from 上半身 to 首).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import quat

# (Japanese name, English alias, parent, rest head in MMD units)
_STANDARD_BONES = (
    ("センター", "center", None, (0.0, 8.0, 0.0)),
    ("上半身", "upper_body", "センター", (0.0, 13.3012, -0.2553)),
    ("上半身2", "upper_body2", "上半身", (0.0, 14.548, -0.1532)),
    ("首", "neck", "上半身2", (0.0, 16.4181, 0.0)),
    ("頭", "head", "首", (0.0, 16.7985, 0.0)),
    ("下半身", "lower_body", "センター", (0.0, 13.2426, -0.2553)),
    ("左肩", "shoulder.L", "上半身2", (0.1364, 16.13, 0.2649)),
    ("左腕", "arm.L", "左肩", (0.8908, 15.6891, 0.3178)),
    ("左ひじ", "elbow.L", "左腕", (3.5906, 14.148, 0.2816)),
    ("左手首", "wrist.L", "左ひじ", (5.2696, 12.725, 0.272)),
    ("右肩", "shoulder.R", "上半身2", (-0.1364, 16.13, 0.2649)),
    ("右腕", "arm.R", "右肩", (-0.8908, 15.6891, 0.3178)),
    ("右ひじ", "elbow.R", "右腕", (-3.5906, 14.148, 0.2816)),
    ("右手首", "wrist.R", "右ひじ", (-5.2696, 12.725, 0.272)),
    ("左足", "leg.L", "下半身", (0.7968, 10.7527, -0.0727)),
    ("左ひざ", "knee.L", "左足", (0.6737, 5.9271, -0.0535)),
    ("左足首", "ankle.L", "左ひざ", (0.8754, 1.34, 0.0)),
    ("左つま先", "toe.L", "左足首", (0.9287, 0.0, -2.4636)),
    ("右足", "leg.R", "下半身", (-0.7968, 10.7527, -0.0727)),
    ("右ひざ", "knee.R", "右足", (-0.6737, 5.9271, -0.0535)),
    ("右足首", "ankle.R", "右ひざ", (-0.8754, 1.34, 0.0)),
    ("右つま先", "toe.R", "右足首", (-0.9287, 0.0, -2.4636)),
    ("左足ＩＫ", "leg_ik.L", None, (0.8754, 1.34, 0.0)),
    ("右足ＩＫ", "leg_ik.R", None, (-0.8754, 1.34, 0.0)),
    ("左つま先ＩＫ", "toe_ik.L", "左足ＩＫ", (0.9287, 0.0, -2.4636)),
    ("右つま先ＩＫ", "toe_ik.R", "右足ＩＫ", (-0.9287, 0.0, -2.4636)),
)


@dataclass(frozen=True)
class IKChain:
    """One MMD IK constraint: ``ik_bone`` pulls ``target`` by rotating ``chain`` (nearest link first)."""

    ik_bone: str
    target: str
    chain: tuple[str, ...]
    iterations: int
    max_angle_per_step_rad: float
    knee_links: tuple[str, ...] = ()  # links turning about local X only, bending forward


STANDARD_IK_CHAINS = (
    IKChain("左足ＩＫ", "左足首", ("左ひざ", "左足"), 40, 2.0, ("左ひざ",)),
    IKChain("右足ＩＫ", "右足首", ("右ひざ", "右足"), 40, 2.0, ("右ひざ",)),
    IKChain("左つま先ＩＫ", "左つま先", ("左足首",), 3, 4.0),
    IKChain("右つま先ＩＫ", "右つま先", ("右足首",), 3, 4.0),
)

#: The bone whose position opens the paper's pose vector.
POSE_POSITION_BONE = "センター"
#: The 19 bones whose rotations follow it, in pose-vector order.
POSE_ROTATION_BONES = (
    "上半身", "上半身2", "首", "頭", "下半身",
    "左肩", "左腕", "左ひじ", "左手首",
    "右肩", "右腕", "右ひじ", "右手首",
    "左足", "左ひざ", "左足首",
    "右足", "右ひざ", "右足首",
)
#: The 20 bones a generated dance keys: the centre and the 19 rotated bones.
POSE_BONES = (POSE_POSITION_BONE,) + POSE_ROTATION_BONES
POSE_DIM = 3 + 4 * len(POSE_ROTATION_BONES)  # 79


def pose_rotation_slice(k: int) -> slice:
    """Columns of the k-th rotation (0..18) inside a 79-d pose vector."""
    return slice(3 + 4 * k, 7 + 4 * k)


def _mirror_columns() -> np.ndarray:
    """(79,) the column of the pose vector each mirrored column takes its value from."""
    def other_side(name: str) -> str:
        return ("右" + name[1:]) if name.startswith("左") else ("左" + name[1:]) if name.startswith("右") else name

    cols = list(range(3))
    for name in POSE_ROTATION_BONES:
        k = POSE_ROTATION_BONES.index(other_side(name))
        cols.extend(range(3 + 4 * k, 7 + 4 * k))
    return np.array(cols)


_MIRROR_COLUMNS = _mirror_columns()
#: (79,) signs of the mirrored pose: the centre's x, and every rotation's y and z (reflection in x = 0).
_MIRROR_SIGNS = np.concatenate([[-1.0, 1.0, 1.0], np.tile([1.0, -1.0, -1.0, 1.0], len(POSE_ROTATION_BONES))])


def mirrored_pose(pose: np.ndarray) -> np.ndarray:
    """Poses ``(..., 79)`` mirrored left to right: the dance seen in a mirror (the standard skeleton is
    symmetric in x).  The centre's x changes sign; each bone takes its other side's rotation
    reflected in the plane x = 0, (x, y, z, w) → (x, −y, −z, w).  Mirroring twice is the identity."""
    pose = np.asarray(pose)
    return pose[..., _MIRROR_COLUMNS] * _MIRROR_SIGNS.astype(pose.dtype)


@dataclass(frozen=True)
class Skeleton:
    """A bone hierarchy in rest pose.

    Attributes:
        names: J Japanese bone names, parents before children.
        names_en: J English aliases.
        parents: (J,) int index of each bone's parent, -1 for roots.
        rest_heads: (J, 3) rest-pose bone heads (MMD units).
        ik_chains: the IK constraints of the rig.
    """

    names: tuple[str, ...]
    names_en: tuple[str, ...]
    parents: np.ndarray
    rest_heads: np.ndarray
    ik_chains: tuple[IKChain, ...] = ()
    _index: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        self._index.update({n: i for i, n in enumerate(self.names)})
        self._index.update({n: i for i, n in enumerate(self.names_en)})
        for j, p in enumerate(self.parents):
            if p >= j:
                raise ValueError(f"bone {self.names[j]!r} is listed before its parent")

    @property
    def num_bones(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a bone by Japanese name or English alias (KeyError if unknown)."""
        return self._index[name]

    def has(self, name: str) -> bool:
        return name in self._index

    def offsets(self) -> np.ndarray:
        """(J, 3) rest offset of each bone head from its parent's head (from the origin for roots)."""
        off = self.rest_heads.copy()
        has_parent = self.parents >= 0
        off[has_parent] -= self.rest_heads[self.parents[has_parent]]
        return off

    def forward_kinematics(self, local_rotations: np.ndarray,
                           local_translations: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
        """World bone heads and rotations from per-bone local transforms, MMD-style.

        Each bone turns about its own head: ``R_j = R_parent ⊗ q_j`` and
        ``p_j = p_parent + R_parent · (offset_j + t_j)``.

        Args:
            local_rotations: (T, J, 4) local quaternions (x, y, z, w).
            local_translations: (T, J, 3) local translations in MMD units, or None.

        Returns:
            positions (T, J, 3) world heads, rotations (T, J, 4) world quaternions.
        """
        local_rotations = np.asarray(local_rotations, dtype=float)
        T, J = local_rotations.shape[:2]
        if J != self.num_bones:
            raise ValueError(f"expected {self.num_bones} bones, got {J}")
        offs = self.offsets()
        pos = np.empty((T, J, 3))
        rot = np.empty((T, J, 4))
        for j in range(J):
            off = offs[j] if local_translations is None else offs[j] + local_translations[:, j]
            p = self.parents[j]
            if p < 0:
                pos[:, j] = off
                rot[:, j] = local_rotations[:, j]
            else:
                pos[:, j] = pos[:, p] + quat.rotate(rot[:, p], off)
                rot[:, j] = quat.multiply(rot[:, p], local_rotations[:, j])
        return pos, rot

    def pose_to_local(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local transforms of every bone from 79-d poses; bones outside the pose rest.

        Args:
            pose: (T, 79) センター position offset + 19 quaternions.

        Returns:
            rotations (T, J, 4), translations (T, J, 3).
        """
        pose = np.asarray(pose, dtype=float)
        if pose.ndim != 2 or pose.shape[1] != POSE_DIM:
            raise ValueError(f"pose must be (T, {POSE_DIM}), got {pose.shape}")
        T = pose.shape[0]
        rot = quat.identity((T, self.num_bones))
        trans = np.zeros((T, self.num_bones, 3))
        trans[:, self.index(POSE_POSITION_BONE)] = pose[:, :3]
        for k, name in enumerate(POSE_ROTATION_BONES):
            rot[:, self.index(name)] = quat.normalize(pose[:, pose_rotation_slice(k)])
        return rot, trans

    def joints_from_pose(self, pose: np.ndarray) -> np.ndarray:
        """(T, J, 3) world joint positions of 79-d poses (T, 79)."""
        rot, trans = self.pose_to_local(pose)
        return self.forward_kinematics(rot, trans)[0]


def _build_standard() -> Skeleton:
    names = tuple(b[0] for b in _STANDARD_BONES)
    index = {n: i for i, n in enumerate(names)}
    return Skeleton(
        names=names,
        names_en=tuple(b[1] for b in _STANDARD_BONES),
        parents=np.array([-1 if b[2] is None else index[b[2]] for b in _STANDARD_BONES]),
        rest_heads=np.array([b[3] for b in _STANDARD_BONES], dtype=float),
        ik_chains=STANDARD_IK_CHAINS,
    )


#: The standard MMD humanoid (Ver2 model) every part of the add-on shares.
STANDARD = _build_standard()
