# SPDX-License-Identifier: GPL-3.0-or-later
"""The sidebar: 3D View → N panel → MachineDancing."""
from __future__ import annotations

import bpy

from . import markers
from .direct_operators import draw_direct
from .properties import sequencer_strips_attr, sound_strips, stored_bone_map


def _target(context):
    from .operator_support import active_armature_or_none

    obj = context.scene.machinedancing.target
    if obj is None or obj.type != "ARMATURE":
        obj = active_armature_or_none(context)
    return obj


class _Sidebar:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "MachineDancing"


class VIEW3D_PT_machinedancing(_Sidebar, bpy.types.Panel):
    """Generate a dance for a song on any humanoid armature."""

    bl_label = "MachineDancing"
    bl_idname = "VIEW3D_PT_machinedancing"

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "machinedancing")

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        settings = scene.machinedancing
        layout.use_property_split = False

        row = layout.row()
        row.scale_y = 2.0
        row.operator("machinedancing.generate_dance", text="Generate dance", icon="PLAY")
        draw_direct(layout, context)

        box = layout.box()
        box.label(text="Armature", icon="ARMATURE_DATA")
        box.prop(settings, "target", text="")
        obj = _target(context)
        if settings.target is None:
            box.label(text=f"Using active: {obj.name}" if obj else "Select an armature, or create one",
                      icon="INFO")
        box.operator("machinedancing.create_armature", icon="OUTLINER_OB_ARMATURE")

        box = layout.box()
        box.label(text="Music", icon="SOUND")
        box.row().prop(settings, "music_source", expand=True)
        if settings.music_source == "STRIP":
            attr = sequencer_strips_attr(scene)
            if attr is not None and sound_strips(scene):
                box.prop_search(settings, "sound_strip", scene.sequence_editor, attr, text="Strip")
            else:
                box.label(text="No sound strip: add one in the Video Sequencer", icon="ERROR")
        else:
            box.prop(settings, "audio_file", text="")
            box.prop(settings, "audio_start_frame")

        box = layout.box()
        box.label(text="Beats (timeline markers)", icon="MARKER_HLT")
        rng = markers.marker_frame_range(scene)
        n = len(scene.timeline_markers)
        bars = sum(1 for m in scene.timeline_markers if m.name.lower().startswith("bar"))
        box.label(text=f"{n} markers, {bars} bar starts" + (f", frames {rng[0]}-{rng[1]}" if rng else ""))
        box.operator("machinedancing.detect_beats", icon="REC")
        row = box.row(align=True)
        row.enabled = n > 0
        row.operator("machinedancing.halve_tempo", text="½ tempo")
        row.operator("machinedancing.double_tempo", text="2× tempo")
        row = box.row(align=True)
        row.enabled = n > 0
        row.operator("machinedancing.shift_bars", text="Bar earlier", icon="TRIA_LEFT").beats = -1
        row.operator("machinedancing.shift_bars", text="Bar later", icon="TRIA_RIGHT").beats = 1
        row = box.row(align=True)
        row.enabled = n > 0
        row.operator("machinedancing.shift_half_beat", text="½ beat earlier", icon="TRIA_LEFT").direction = -1
        row.operator("machinedancing.shift_half_beat", text="½ beat later", icon="TRIA_RIGHT").direction = 1
        unsure = markers.unsure_markers(scene)
        if unsure:
            box.label(text=f"{len(unsure)} unsure beats ('?') from frame {unsure[0].frame}", icon="QUESTION")

        box = layout.box()
        box.label(text="Model", icon="OUTLINER_DATA_GP_LAYER" if bpy.app.version >= (4, 3) else "MODIFIER")
        box.row().prop(settings, "model_source", expand=True)
        if settings.model_source == "FILE":
            box.prop(settings, "model_file", text="")
        row = box.row(align=True)
        row.prop(settings, "seed")
        row.prop(settings, "variation", slider=True)
        box.prop(settings, "beat_accent", slider=True)

        box = layout.box()
        box.label(text="The music directs", icon="SEQ_STRIP_DUPLICATE" if bpy.app.version >= (4, 0) else "SOUND")
        box.prop(settings, "follow_repeats")
        row = box.row()
        row.active = settings.follow_repeats
        row.prop(settings, "repeat_mode", expand=True)
        box.prop(settings, "follow_energy")
        if settings.sections:
            col = box.column(align=True)
            col.label(text="Sections (bars):")
            parts = settings.sections.split(" · ")
            for start in range(0, len(parts), SECTIONS_PER_ROW):
                col.label(text="   ".join(parts[start:start + SECTIONS_PER_ROW]))

        box = layout.box()
        box.label(text="Frames and keys", icon="KEYINGSET")
        box.prop(settings, "use_marker_range")
        col = box.column(align=True)
        if settings.use_marker_range:
            col.label(text=f"Frames {rng[0]}-{rng[1]}" if rng else "No markers yet")
        else:
            col.prop(settings, "frame_start")
            col.prop(settings, "frame_end")
        box.prop(settings, "key_density")
        if settings.key_density == "REDUCED":
            col = box.column(align=True)
            col.prop(settings, "key_rotation_tolerance", text="Rotation (°)")
            col.prop(settings, "key_position_tolerance", text="Position")


#: Sections shown per line of the panel (``A 1–8`` each).
SECTIONS_PER_ROW = 4


class VIEW3D_PT_machinedancing_bones(_Sidebar, bpy.types.Panel):
    """Which bone of the armature plays each standard MMD bone."""

    bl_label = "Bone mapping"
    bl_idname = "VIEW3D_PT_machinedancing_bones"
    bl_parent_id = "VIEW3D_PT_machinedancing"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        from .retarget import FAMILY_LABELS, REQUIRED_ROLES, ROLES, auto_map
        from ..core.motion.skeleton import STANDARD

        layout = self.layout
        obj = _target(context)
        if obj is None:
            layout.label(text="No armature", icon="INFO")
            return
        stored = stored_bone_map(obj)
        if stored is None:
            found = auto_map(obj.data.bones.keys())
            layout.label(text=f"Found by name: {FAMILY_LABELS.get(found.family, found.family)}")
            col = layout.column(align=True)
            for role in ROLES:
                row = col.row()
                en = STANDARD.names_en[STANDARD.index(role)]
                row.label(text=f"{role} ({en})")
                bone = found.bones.get(role)
                row.label(text=bone or ("missing (required)" if role in REQUIRED_ROLES else "—"),
                          icon="CHECKMARK" if bone else ("ERROR" if role in REQUIRED_ROLES else "BLANK1"))
            layout.operator("machinedancing.auto_map_bones", text="Edit mapping", icon="GREASEPENCIL")
            return
        settings = obj.machinedancing
        layout.label(text=f"Mapping: {settings.bone_map_family or 'custom'}")
        col = layout.column(align=True)
        for item in settings.bone_map:
            row = col.row(align=True)
            row.label(text=f"{item.role} ({item.role_en})")
            row.prop_search(item, "bone", obj.data, "bones", text="")
        missing = stored.missing_required
        if missing:
            layout.label(text="Required: " + ", ".join(missing), icon="ERROR")
        layout.operator("machinedancing.auto_map_bones", text="Map again by name", icon="FILE_REFRESH")


class VIEW3D_PT_machinedancing_files(_Sidebar, bpy.types.Panel):
    """VMD import / export and training."""

    bl_label = "VMD and training"
    bl_idname = "VIEW3D_PT_machinedancing_files"
    bl_parent_id = "VIEW3D_PT_machinedancing"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        row = layout.row(align=True)
        row.operator("machinedancing.import_vmd", text="Import VMD", icon="IMPORT")
        row.operator("machinedancing.export_vmd", text="Export VMD", icon="EXPORT")
        layout.operator("machinedancing.train_model", text="Train model…", icon="FILE_FOLDER")


classes = (VIEW3D_PT_machinedancing, VIEW3D_PT_machinedancing_bones, VIEW3D_PT_machinedancing_files)
