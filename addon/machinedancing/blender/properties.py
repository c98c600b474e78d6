# SPDX-License-Identifier: GPL-3.0-or-later
"""Settings of the MachineDancing panel (per scene) and each armature's bone mapping (per object)."""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from ..core.model.beat_accent import DEFAULT_BEAT_ACCENT
from .retarget import FAMILY_LABELS, ROLES, BoneMap, auto_map


def _is_armature(self, obj) -> bool:
    return obj is not None and obj.type == "ARMATURE"


def sequencer_strips_attr(scene) -> str | None:
    """Name of the sequencer collection listing every strip ('strips_all' on 4.4+, else 'sequences_all')."""
    ed = scene.sequence_editor
    if ed is None:
        return None
    return "strips_all" if hasattr(ed, "strips_all") else "sequences_all"


def sound_strips(scene) -> list:
    """Sound strips of the scene's sequencer (empty when it has none)."""
    attr = sequencer_strips_attr(scene)
    if attr is None:
        return []
    return [s for s in getattr(scene.sequence_editor, attr) if s.type == "SOUND"]


class MACHINEDANCING_PG_bone_map_item(bpy.types.PropertyGroup):
    """One role of the standard humanoid and the rig bone that plays it."""

    role: StringProperty(name="Role", description="Standard MMD bone (Japanese name)")
    role_en: StringProperty(name="Role (English)")
    bone: StringProperty(name="Bone", description="Bone of this armature playing the role (empty: none)")


class MACHINEDANCING_PG_armature(bpy.types.PropertyGroup):
    """Per armature object: its bone mapping as shown (and edited) in the panel."""

    bone_map: CollectionProperty(type=MACHINEDANCING_PG_bone_map_item)
    bone_map_family: StringProperty(name="Naming", default="")
    bone_map_index: IntProperty(default=0)


class MACHINEDANCING_PG_scene(bpy.types.PropertyGroup):
    """The panel's settings."""

    target: PointerProperty(
        name="Armature", type=bpy.types.Object, poll=_is_armature,
        description="Armature to dance (the active armature when empty)")
    music_source: EnumProperty(
        name="Music", default="STRIP",
        items=(("STRIP", "Sound strip", "A sound strip of the Video Sequencer (its start frame is the song's time 0)"),
               ("FILE", "File", "An audio file on disk")))
    sound_strip: StringProperty(
        name="Sound strip", description="Sound strip of the Video Sequencer (the first one when empty)")
    audio_file: StringProperty(name="Audio file", subtype="FILE_PATH",
                               description="Song (wav, mp3, ogg, flac...)")
    audio_start_frame: IntProperty(
        name="Song starts at", default=1,
        description="Scene frame at which the audio file's time 0 plays")
    model_source: EnumProperty(
        name="Model", default="BUNDLED",
        items=(("BUNDLED", "Bundled", "The model shipped with the add-on"),
               ("FILE", "File", "A model trained with Train model (.npz)")))
    model_file: StringProperty(name="Model file", subtype="FILE_PATH", description="A MachineDancing model (.npz)")
    seed: IntProperty(name="Seed", default=0, min=0, description="Random seed of the variation")
    variation: FloatProperty(
        name="Variation", default=0.0, min=0.0, max=1.0, subtype="FACTOR",
        description="0 = each vocabulary's mean motion; more adds seeded samples from its Gaussian process")
    beat_accent: FloatProperty(
        name="Beat accent", default=DEFAULT_BEAT_ACCENT, min=0.0, max=1.0, subtype="FACTOR",
        description="How much the motion slows into each beat and hurries between beats (poses kept, "
                    "only their timing within the beat; 0 = off, 1 = a stop on every beat)")
    follow_repeats: BoolProperty(
        name="Repeat with the music", default=True,
        description="Repeated music is danced with the moves of its first occurrence, and contrasting "
                    "sections with different moves")
    repeat_mode: EnumProperty(
        name="Repeats", default="SAME",
        items=(("SAME", "Same", "A repeat is danced with the same moves"),
               ("MIRROR", "Mirrored", "Every other repeat is danced mirrored left to right"),
               ("VARY", "Varied", "A repeat is danced with a variation of the same moves (a draw of its own)")))
    follow_energy: BoolProperty(
        name="Energy follows the music", default=True,
        description="The moves' energy follows the music's intensity: quiet bars calmer, loud bars livelier")
    sections: StringProperty(
        name="Sections", default="",
        description="The song's sections found by the last Generate Dance (bars as the beat markers number them)")
    use_marker_range: BoolProperty(
        name="Range from markers", default=True,
        description="Dance from the first beat marker to the last one")
    frame_start: IntProperty(name="Start", default=1, min=0)
    frame_end: IntProperty(name="End", default=250, min=0)
    key_density: EnumProperty(
        name="Key density", default="REDUCED",
        items=(("REDUCED", "Reduced", "Sparse bezier keys, like a hand-made dance (keys prefer beats and "
                                      "half-beats), within the tolerances below at every frame: easy to edit"),
               ("EVERY_FRAME", "Every frame", "A linear key per bone on every frame (the exact generated motion)")))
    key_rotation_tolerance: FloatProperty(
        name="Rotation tolerance", default=1.0, min=0.05, max=45.0, soft_max=10.0, precision=2,
        description="Largest rotation error of any bone at any frame, degrees (larger: sparser keys)")
    key_position_tolerance: FloatProperty(
        name="Position tolerance", default=0.02, min=0.001, max=10.0, soft_max=1.0, precision=3,
        description="Largest error of the centre's position at any frame, MMD units (0.02 = 1.6 mm)")


def stored_bone_map(obj) -> BoneMap | None:
    """The mapping stored on the object (from the panel), or None when none is stored."""
    settings = getattr(obj, "machinedancing", None)
    if settings is None or len(settings.bone_map) == 0:
        return None
    bones = obj.data.bones
    found = {item.role: item.bone for item in settings.bone_map if item.bone and item.bone in bones}
    return BoneMap({r: found[r] for r in ROLES if r in found}, settings.bone_map_family or "custom")


def bone_map_for(obj) -> BoneMap:
    """The bone mapping used for ``obj``: the stored one, else found from the bone names."""
    return stored_bone_map(obj) or auto_map(obj.data.bones.keys())


def checked_bone_map(obj, bone_map: BoneMap | None = None) -> BoneMap | None:
    """The mapping a motion goes onto ``obj`` through (``bone_map``, else :func:`bone_map_for`),
    checked: a missing required bone raises the user error naming it.  None for no armature
    (the import makes a standard one)."""
    if obj is None:
        return None
    rig_map = bone_map or bone_map_for(obj)
    rig_map.check(obj.name)
    return rig_map


def store_bone_map(obj, bone_map: BoneMap) -> None:
    """Write a mapping into the object's panel settings (one row per role)."""
    from ..core.motion.skeleton import STANDARD

    settings = obj.machinedancing
    settings.bone_map.clear()
    for role in ROLES:
        item = settings.bone_map.add()
        item.role = role
        item.role_en = STANDARD.names_en[STANDARD.index(role)]
        item.bone = bone_map.bones.get(role, "")
    settings.bone_map_family = FAMILY_LABELS.get(bone_map.family, bone_map.family)


classes = (MACHINEDANCING_PG_bone_map_item, MACHINEDANCING_PG_armature, MACHINEDANCING_PG_scene)


def register_properties() -> None:
    bpy.types.Scene.machinedancing = PointerProperty(type=MACHINEDANCING_PG_scene)
    bpy.types.Object.machinedancing = PointerProperty(type=MACHINEDANCING_PG_armature)


def unregister_properties() -> None:
    del bpy.types.Object.machinedancing
    del bpy.types.Scene.machinedancing
