# SPDX-License-Identifier: GPL-3.0-or-later
"""Which bone (or capture joint) of a skeleton plays each standard MMD role, found from the names.

Shared by the Blender side (any armature) and the BVH converter (any capture).
Naming families (:func:`auto_map`): the Japanese MMD names (``左腕``, also
``腕.L``), mmd_tools' / PMX English names (``Arm.L``, ``arm_L``, ``UpperBody``),
Mixamo (``mixamorig:LeftArm``), Rigify deform bones (``DEF-upper_arm.L``), VRM
humanoid names (``leftUpperArm``, VRoid's ``J_Bip_L_UpperArm``), Rokoko Studio
(``LeftThigh``, ``Spine1``..``Spine4``), Poser / Second Life BVH (``hip``,
``abdomen``, ``lShldr``, ``lForeArm``, ``lThigh``, ``lShin``) and the Second Life
avatar's own (``mPelvis``, ``mShoulderLeft``), Blender's meta-rig names (what
Blender's BVH exporter writes for a meta-rig: ``spine.001``, ``upper_arm.L``) and
common ``.L``/``.R`` names (``upper_arm.L``, ``forearm_R``, ``thigh.L``...).  For
captures, CMU's original ASF names too (``lowerback``, ``lhumerus``,
``lfemur``; :data:`BVH_FAMILIES`).  The family matching the most names wins and
the others fill its gaps.  Required roles (hips, spine, head, arms, elbows, legs,
knees) must be found; 上半身2 (chest), centre, neck, shoulders, wrists and ankles
are optional.

Anything else: a joint map file (:func:`read_bone_map_file`), TOML::

    auto = true                 # fill the roles not listed from the names (default)
    [bones]                     # standard role (Japanese or English) = joint name
    lower_body = "Pelvis"
    upper_body = "Spine_01"
    "arm.L" = "L_UpperArm"      # keys with a dot need quotes
    "shoulder.R" = ""           # "" = no joint plays this role
"""
from __future__ import annotations

import functools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserInputError
from .skeleton import POSE_BONES, STANDARD

class BoneMappingError(UserInputError):
    """An armature whose bones cannot be matched to the standard MMD humanoid."""


#: The roles a dance drives: the standard bones of the 79-d pose.
ROLES = POSE_BONES
#: Roles that must be found on an armature.
REQUIRED_ROLES = ("下半身", "上半身", "頭", "左腕", "左ひじ", "右腕", "右ひじ", "左足", "左ひざ", "右足", "右ひざ")
OPTIONAL_ROLES = tuple(r for r in ROLES if r not in REQUIRED_ROLES)

_SIDES = {"左": "L", "右": "R"}


def _key(name: str) -> str:
    """Name compared without case, spaces, dots, underscores, hyphens or colons."""
    return re.sub(r"[\s._\-:]", "", name).lower()


def _strip_mixamo(name: str) -> str:
    return re.sub(r"^mixamorig\d*[:_]?", "", name, flags=re.IGNORECASE)


def _sided(role: str) -> tuple[str | None, str]:
    """('L'|'R'|None, stem) of a role: '左腕' -> ('L', '腕')."""
    if role[0] in _SIDES:
        return _SIDES[role[0]], role[1:]
    return None, role


# Per family: role stem -> candidate names.  Sided stems get the family's side forms.
_MMD_TOOLS_EN = {
    "センター": ["Center"], "上半身": ["UpperBody", "upper body", "upper_body"],
    "上半身2": ["UpperBody2", "upper body2", "upper body 2", "upper_body2"],
    "首": ["Neck"], "頭": ["Head"], "下半身": ["LowerBody", "lower body", "lower_body"],
    "肩": ["Shoulder"], "腕": ["Arm"], "ひじ": ["Elbow"], "手首": ["Wrist"],
    "足": ["Leg"], "ひざ": ["Knee"], "足首": ["Ankle"],
}
_MIXAMO = {
    "下半身": ["Hips"], "上半身": ["Spine"], "上半身2": ["Spine2", "Spine1"], "首": ["Neck"], "頭": ["Head"],
    "肩": ["Shoulder"], "腕": ["Arm"], "ひじ": ["ForeArm"], "手首": ["Hand"],
    "足": ["UpLeg"], "ひざ": ["Leg"], "足首": ["Foot"],
}
_RIGIFY = {
    "下半身": ["spine"], "上半身": ["spine.001"], "上半身2": ["spine.003", "spine.002"],
    "首": ["spine.004"], "頭": ["spine.006", "spine.005"],
    "肩": ["shoulder"], "腕": ["upper_arm"], "ひじ": ["forearm"], "手首": ["hand"],
    "足": ["thigh"], "ひざ": ["shin"], "足首": ["foot"],
}
_VRM = {
    "下半身": ["hips"], "上半身": ["spine"], "上半身2": ["upperChest", "chest"], "首": ["neck"], "頭": ["head"],
    "肩": ["Shoulder"], "腕": ["UpperArm"], "ひじ": ["LowerArm"], "手首": ["Hand"],
    "足": ["UpperLeg"], "ひざ": ["LowerLeg"], "足首": ["Foot"],
}
_VROID = {
    "下半身": ["Hips"], "上半身": ["Spine"], "上半身2": ["UpperChest", "Chest"], "首": ["Neck"], "頭": ["Head"],
    "肩": ["Shoulder"], "腕": ["UpperArm"], "ひじ": ["LowerArm"], "手首": ["Hand"],
    "足": ["UpperLeg"], "ひざ": ["LowerLeg"], "足首": ["Foot"],
}
_GENERIC = {
    "センター": ["root_center", "center"], "下半身": ["hips", "pelvis", "hip"], "上半身": ["spine", "spine1", "abdomen"],
    "上半身2": ["chest", "upper_chest", "spine2", "spine_02", "spine.002"], "首": ["neck"], "頭": ["head"],
    "肩": ["shoulder", "clavicle", "collar"], "腕": ["upper_arm", "upperarm", "arm"],
    "ひじ": ["forearm", "lower_arm", "lowerarm", "elbow"], "手首": ["hand", "wrist"],
    "足": ["thigh", "upper_leg", "upperleg", "upleg"], "ひざ": ["shin", "calf", "lower_leg", "lowerleg", "knee"],
    "足首": ["foot", "ankle"],
}


_ROKOKO = {
    "下半身": ["Hips"], "上半身": ["Spine1", "Spine"], "上半身2": ["Spine3", "Spine2"], "首": ["Neck"], "頭": ["Head"],
    "肩": ["Shoulder"], "腕": ["Arm"], "ひじ": ["ForeArm"], "手首": ["Hand"],
    "足": ["Thigh"], "ひざ": ["Shin"], "足首": ["Foot"],
}
_POSER = {
    "下半身": ["hip"], "上半身": ["abdomen"], "上半身2": ["chest"], "首": ["neck"], "頭": ["head"],
    "肩": ["Collar"], "腕": ["Shldr"], "ひじ": ["ForeArm"], "手首": ["Hand"],
    "足": ["Thigh"], "ひざ": ["Shin"], "足首": ["Foot"],
}
_SECOND_LIFE = {
    "下半身": ["mPelvis"], "上半身": ["mTorso"], "上半身2": ["mChest"], "首": ["mNeck"], "頭": ["mHead"],
    "肩": ["mCollar"], "腕": ["mShoulder"], "ひじ": ["mElbow"], "手首": ["mWrist"],
    "足": ["mHip"], "ひざ": ["mKnee"], "足首": ["mAnkle"],
}
_CMU_ASF = {
    "下半身": ["root"], "上半身": ["lowerback"], "上半身2": ["thorax", "upperback"], "首": ["lowerneck", "upperneck"],
    "頭": ["head"], "肩": ["clavicle"], "腕": ["humerus"], "ひじ": ["radius"], "手首": ["wrist"],
    "足": ["femur"], "ひざ": ["tibia"], "足首": ["foot"],
}
#: Per family: (role stem -> candidate stems, central name format, sided name formats).
#: Formats take {s} (the stem), {side} (L/R), {l} (l/r), {word} (Left/Right), {lword} (left/right).
_FAMILY_SPECS = {
    "mmd_en": (_MMD_TOOLS_EN, ("{s}",), ("{s}.{side}", "{s}_{side}", "{word}{s}")),
    "mixamo": (_MIXAMO, ("{s}",), ("{word}{s}",)),
    "rigify": (_RIGIFY, ("DEF-{s}",), ("DEF-{s}.{side}",)),
    "vroid": (_VROID, ("J_Bip_C_{s}",), ("J_Bip_{side}_{s}",)),
    "vrm": (_VRM, ("{s}",), ("{lword}{s}",)),
    "rokoko": (_ROKOKO, ("{s}",), ("{word}{s}",)),
    "poser": (_POSER, ("{s}",), ("{l}{s}",)),
    "second_life": (_SECOND_LIFE, ("{s}",), ("{s}{word}",)),
    "metarig": (_RIGIFY, ("{s}",), ("{s}.{side}",)),
    "generic": (_GENERIC, ("{s}",), ("{s}.{side}", "{s}_{side}", "{side}_{s}", "{word}{s}", "{s}{word}", "{side}{s}")),
    "cmu_asf": (_CMU_ASF, ("{s}",), ("{l}{s}",)),
}


def _family_candidates(family: str, role: str) -> list[str]:
    """Candidate bone names (any case/separators) of one role in one naming family."""
    side, stem = _sided(role)
    if family == "mmd":
        if side is None:
            return [role]
        return [role, f"{stem}.{side}", f"{stem}_{side}"]
    table, central, sided = _FAMILY_SPECS[family]
    stems = table.get(stem if side else role, [])
    if side is None:
        return [f.format(s=s) for s in stems for f in central]
    word = {"L": "Left", "R": "Right"}[side]
    return [f.format(s=s, side=side, l=side.lower(), word=word, lword=word.lower()) for s in stems for f in sided]


#: Families tried for an armature, in tie-break order.
FAMILIES = ("mmd", "mmd_en", "mixamo", "rigify", "vroid", "vrm", "rokoko", "poser", "second_life", "metarig",
            "generic")
#: Families tried for a motion capture's joints: also CMU's ASF names (whose ``root`` would be
#: a wrong guess for an armature's master bone).
BVH_FAMILIES = FAMILIES + ("cmu_asf",)
FAMILY_LABELS = {"mmd": "MMD (Japanese)", "mmd_en": "MMD English / mmd_tools", "mixamo": "Mixamo",
                 "rigify": "Rigify (DEF-)", "vroid": "VRoid", "vrm": "VRM humanoid", "rokoko": "Rokoko",
                 "poser": "Poser / Second Life BVH", "second_life": "Second Life avatar",
                 "metarig": "Blender meta-rig", "generic": ".L/.R names", "cmu_asf": "CMU ASF"}


@dataclass
class BoneMap:
    """Which rig bone plays each standard role.

    Attributes:
        bones: role (Japanese standard name) -> rig bone name, for the roles found.
        family: the naming family that matched most bones.
    """

    bones: dict[str, str]
    family: str = "custom"

    @property
    def missing_required(self) -> list[str]:
        return [r for r in REQUIRED_ROLES if r not in self.bones]

    @property
    def missing_optional(self) -> list[str]:
        return [r for r in OPTIONAL_ROLES if r not in self.bones]

    def check(self, armature_name: str = "the armature", *, fix: str | None = None) -> None:
        """Raise :class:`BoneMappingError` naming what is missing (nothing found, or required roles).

        ``fix`` replaces the advice (default: the MachineDancing panel's bone mapping).
        """
        if not self.bones:
            raise BoneMappingError(
                f"{armature_name}: no bone matches a humanoid (MMD, Mixamo, Rigify, VRM, Rokoko, Poser or "
                f".L/.R names); {fix or 'map the bones in the MachineDancing panel or create the standard armature'}")
        missing = self.missing_required
        if missing:
            names = ", ".join(f"{r} ({STANDARD.names_en[STANDARD.index(r)]})" for r in missing)
            raise BoneMappingError(
                f"{armature_name}: required bone(s) not found: {names}; "
                f"{fix or 'pick them in the MachineDancing panel' + chr(39) + 's bone mapping'}")


@functools.lru_cache(maxsize=None)
def _candidate_keys(family: str, role: str) -> tuple[str, ...]:
    """:func:`_key` of each of :func:`_family_candidates` (fixed tables: made once)."""
    return tuple(_key(c) for c in _family_candidates(family, role))


def _match_family(family: str, by_key: dict[str, str], used: set[str]) -> dict[str, str]:
    found: dict[str, str] = {}
    for role in ROLES:
        for key in _candidate_keys(family, role):
            name = by_key.get(key)
            if name is not None and name not in used and name not in found.values():
                found[role] = name
                break
    return found


def auto_map(bone_names, families: tuple[str, ...] = FAMILIES) -> BoneMap:
    """Map standard roles to bones of an armature (or joints of a capture) from their names.

    Args:
        bone_names: the bone names (any order).
        families: the naming families to try, in tie-break order (:data:`BVH_FAMILIES` for captures).

    Returns:
        A :class:`BoneMap` (possibly incomplete; call ``.check()``).
    """
    names = list(bone_names)
    by_key: dict[str, str] = {}
    for n in names:  # Mixamo prefixes (mixamorig:, mixamorig1:) are not part of the name
        by_key.setdefault(_key(n), n)
        by_key.setdefault(_key(_strip_mixamo(n)), n)
    results = {f: _match_family(f, by_key, set()) for f in families}
    best = max(families, key=lambda f: (len(results[f]), -families.index(f)))
    mapping = dict(results[best])
    if not mapping:
        return BoneMap({}, "none")
    for f in families:  # fill the gaps from the other families
        if f == best:
            continue
        for role, name in _match_family(f, by_key, set(mapping.values())).items():
            mapping.setdefault(role, name)
    ordered = {r: mapping[r] for r in ROLES if r in mapping}
    return BoneMap(ordered, best)




# --------------------------------------------------------------------------- joint map files

def role_keys() -> dict[str, str]:
    """Names a map file may give a role by: the Japanese role names and their English aliases."""
    keys = {}
    for role in ROLES:
        keys[role] = role
        keys[STANDARD.names_en[STANDARD.index(role)]] = role
    return keys


@dataclass(frozen=True)
class BoneMapFile:
    """A joint map file: ``bones`` role -> name ('' = no joint plays it); ``auto``: fill the
    other roles from the names."""

    path: Path
    bones: dict[str, str]
    auto: bool = True


def read_bone_map_file(path) -> BoneMapFile:
    """Read a joint map file (TOML, see the module docstring).

    Raises:
        BoneMappingError: unreadable TOML, an unknown role, a value that is not a name.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise BoneMappingError(f"{path}: joint map file not found; check the --map path") from None
    except IsADirectoryError:
        raise BoneMappingError(f"{path}: is a folder; give the joint map file (.toml) itself") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise BoneMappingError(f"{path}: not a readable TOML joint map ({exc}); see the README's joint "
                               f"map example") from None
    unknown = set(doc) - {"auto", "bones"}
    if unknown:
        raise BoneMappingError(f"{path}: unknown field(s) {sorted(unknown)}; a joint map has 'auto' and a "
                               f"[bones] table")
    auto = doc.get("auto", True)
    if not isinstance(auto, bool):
        raise BoneMappingError(f"{path}: auto must be true or false, got {auto!r}")
    table = doc.get("bones", {})
    if not isinstance(table, dict):
        raise BoneMappingError(f"{path}: bones must be a table ([bones] with role = \"joint name\" lines)")
    keys = role_keys()
    bones: dict[str, str] = {}
    for key, value in table.items():
        role = keys.get(key)
        if role is None:
            allowed = ", ".join(STANDARD.names_en[STANDARD.index(r)] for r in ROLES)
            raise BoneMappingError(f"{path}: unknown role {key!r} in [bones]; roles are the Japanese bone "
                                   f"names or {allowed}")
        if not isinstance(value, str):
            raise BoneMappingError(f"{path}: [bones] {key} must be a joint name in quotes (or \"\" for none), "
                                   f"got {value!r}")
        if role in bones:
            raise BoneMappingError(f"{path}: role {key!r} is given twice in [bones]")
        bones[role] = value
    return BoneMapFile(path, bones, auto)


def apply_bone_map_file(bone_names, map_file: BoneMapFile, families: tuple[str, ...] = FAMILIES) -> BoneMap:
    """The bone map of ``bone_names`` with ``map_file``'s roles (and, if ``auto``, the rest from names).

    Raises:
        BoneMappingError: a name the file gives that ``bone_names`` does not have.
    """
    names = list(bone_names)
    present = set(names)
    for role, name in map_file.bones.items():
        if name and name not in present:
            close = [n for n in names if _key(n) == _key(name)]
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise BoneMappingError(f"{map_file.path}: [bones] gives {name!r} for {role} but there is no joint "
                                   f"of that name{hint}; use the names as the file writes them")
    given = {r: n for r, n in map_file.bones.items() if n}
    mapping = dict(given)
    family = "custom"
    if map_file.auto:
        rest = [n for n in names if n not in set(given.values())]
        found = auto_map(rest, families)
        for role, name in found.bones.items():
            if role not in map_file.bones:
                mapping.setdefault(role, name)
    return BoneMap({r: mapping[r] for r in ROLES if r in mapping}, family)
