# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators (ids stable for scripts):

``machinedancing.create_armature``  the standard MMD armature with its mannequin
``machinedancing.import_vmd``       filepath: onto the active armature, or a new standard one
``machinedancing.import_bvh``       filepath (+ joint_map): a motion capture, the same way
``machinedancing.export_vmd``       filepath: the armature's action as VMD (IK-keyed legs kept, else FK with IK off)
``machinedancing.detect_beats``     beat markers from the music
``machinedancing.halve_tempo``      beat markers: every other beat, two bars become one
``machinedancing.double_tempo``     beat markers: a beat between every two, every bar becomes two
``machinedancing.shift_bars``       beats (±1), from_current_frame: bar starts a beat later / earlier
``machinedancing.shift_half_beat``  direction (±1), from_current_frame (on): the beats half a beat later / earlier
``machinedancing.generate_dance``   a new action on the armature from music + markers + model
``machinedancing.train_model``      directory (a folder of dances + songs) or manifest (.toml): train a model;
                                   filepath: the model file (in the file dialog, a selected .toml is the manifest)
``machinedancing.auto_map_bones``   store the automatic bone mapping so it can be edited

Every operator checks its input before touching the scene; bad input
(:class:`~..core.errors.UserInputError`) is reported with what to do and leaves
the scene as it was.  Work taking more than a moment reports progress through
``window_manager.progress_*`` (harmless in background mode).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core.errors import UserInputError
from . import markers
from .operator_support import (_fail, active_armature_or_none, dance_frame_range, leave_edit_mode, model_argument,
                               music_source, output_file, progress_reporter, run_import, song_start_frame,
                               target_armature)
from .properties import bone_map_for, store_bone_map

_UNDO = {"REGISTER", "UNDO"}


# --------------------------------------------------------------------------- operators

class MACHINEDANCING_OT_create_armature(bpy.types.Operator):
    """Create the standard MMD armature (Japanese bone names) with a mannequin for previews"""

    bl_idname = "machinedancing.create_armature"
    bl_label = "Create Standard Armature"
    bl_options = _UNDO

    with_mannequin: BoolProperty(name="Mannequin", default=True,
                                 description="Also create a capsule mannequin bound to the bones")

    def execute(self, context):
        from .armature import create_standard_armature

        try:
            obj = create_standard_armature(context, with_mannequin=self.with_mannequin)
        except Exception as exc:
            return _fail(self, exc)
        context.scene.machinedancing.target = obj
        self.report({"INFO"}, f"created {obj.name}")
        return {"FINISHED"}


class MACHINEDANCING_OT_import_vmd(bpy.types.Operator, ImportHelper):
    """Import a VMD dance onto the active armature (or a new standard armature), as a new action"""

    bl_idname = "machinedancing.import_vmd"
    bl_label = "Import VMD Dance"
    bl_options = _UNDO

    filename_ext = ".vmd"
    filter_glob: StringProperty(default="*.vmd", options={"HIDDEN"})

    def execute(self, context):
        from .vmd_import import import_vmd

        result = run_import(self, context, import_vmd)
        if result is None:
            return {"CANCELLED"}
        a, b = result.frame_range
        self.report({"INFO"}, f"imported {Path(self.filepath).name} onto {result.armature.name}: "
                              f"action {result.action.name!r}, frames {a}-{b}, {result.sparse_keys} keys")
        return {"FINISHED"}


class MACHINEDANCING_OT_import_bvh(bpy.types.Operator, ImportHelper):
    """Import a BVH motion capture onto the active armature (or a new standard armature), as a new action"""

    bl_idname = "machinedancing.import_bvh"
    bl_label = "Import Motion Capture (BVH)"
    bl_options = _UNDO

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    joint_map: StringProperty(name="Joint map", subtype="FILE_PATH", default="",
                              description="Optional TOML joint map (standard role = joint name) for joint "
                                          "names the automatic matching does not know")
    plant_feet: BoolProperty(name="Plant feet", default=False,
                             description="Hold each standing foot where it landed and keep the lowest sole on "
                                         "the floor (captures skate too); the upper body as captured")

    def execute(self, context):
        from .bvh_io import import_bvh

        result = run_import(self, context, import_bvh,
                            joint_map=bpy.path.abspath(self.joint_map) if self.joint_map else None,
                            plant_feet=self.plant_feet)
        if result is None:
            return {"CANCELLED"}
        a, b = result.frame_range
        self.report({"INFO"}, f"imported {Path(self.filepath).name} onto {result.armature.name}: "
                              f"action {result.action.name!r}, frames {a}-{b} at {result.fps:g} fps")
        return {"FINISHED"}


class MACHINEDANCING_OT_export_vmd(bpy.types.Operator, ExportHelper):
    """Export the armature's action as a VMD motion (legs keyed through IK stay so; FK legs with IK off)"""

    bl_idname = "machinedancing.export_vmd"
    bl_label = "Export VMD Dance"
    bl_options = {"REGISTER"}

    filename_ext = ".vmd"
    filter_glob: StringProperty(default="*.vmd", options={"HIDDEN"})
    reduce_keys: BoolProperty(
        name="Reduce keys", default=True,
        description="An action keyed on every frame gets sparse bezier keys (within the panel's key "
                    "tolerances); a sparse action keeps its own keys either way")

    def execute(self, context):
        try:
            from ..core.motion.keyreduce import Tolerance
            from .vmd_export import export_vmd

            path = output_file(self.filepath, "VMD")
            obj = active_armature_or_none(context) or target_armature(context)
            leave_edit_mode(context, obj)
            settings = context.scene.machinedancing
            tolerance = Tolerance(rotation_deg=settings.key_rotation_tolerance,
                                  position=settings.key_position_tolerance)
            with progress_reporter(context) as progress:
                info = export_vmd(obj, path, reduce_keys=self.reduce_keys, tolerance=tolerance, progress=progress)
        except Exception as exc:
            return _fail(self, exc)
        self.report({"INFO"}, f"wrote {self.filepath}: VMD frames {info['frames'][0]}-{info['frames'][1]}, "
                              f"{info['keys']} keys" + (" (reduced)" if info["reduced"] else ""))
        return {"FINISHED"}


class MACHINEDANCING_OT_detect_beats(bpy.types.Operator):
    """Detect the music's beats and bars and write them as timeline markers (bar starts named 'Bar N')"""

    bl_idname = "machinedancing.detect_beats"
    bl_label = "Detect Beats"
    bl_options = _UNDO

    def execute(self, context):
        scene = context.scene
        try:
            from ..core.music import audio, beats

            with music_source(context) as (path, zero_frame, _name), progress_reporter(context) as progress:
                progress(0.05, f"loading {path.name}")
                y, sr = audio.load_audio(path)
                progress(0.4, "tracking beats")
                tracking = beats.track_beats(y, sr)
                progress(0.95, "writing markers")
        except Exception as exc:
            return _fail(self, exc)
        grid = tracking.grid
        n = markers.grid_to_markers(scene, grid, zero_frame, unsure=tracking.unsure)
        doubt = ""
        if tracking.unsure.any():
            doubt = (f"; {int(tracking.unsure.sum())} beats of low confidence (markers ending in "
                     f"'{markers.UNSURE_MARK}', at {beats.format_spans(tracking.unsure_spans(), 3)}): listen there")
        self.report({"INFO"}, f"{n} beat markers, {grid.num_bars} bars at {grid.tempo_bpm():.1f} BPM{doubt}; if the "
                              "tempo, the beats or the bar starts are wrong, correct them with the buttons below "
                              "Detect Beats")
        return {"FINISHED"}


class _BeatMarkerCorrection:
    """Shared by the correction operators: edit the beat markers in place (``markers.edit_markers``)."""

    bl_options = _UNDO

    def edit(self, grid, context, zero_frame):
        raise NotImplementedError

    def playhead_time(self, context, zero_frame) -> float | None:
        """The song time (s) at the current frame if the operator's ``from_current_frame`` is on, else None."""
        scene = context.scene
        return (scene.frame_current - zero_frame) / markers.scene_fps(scene) if self.from_current_frame else None

    def execute(self, context):
        try:
            zero = song_start_frame(context)
            grid = markers.edit_markers(context.scene, lambda g: self.edit(g, context, zero), zero)
        except Exception as exc:
            return _fail(self, exc)
        self.report({"INFO"}, f"{grid.num_beats} beat markers, {grid.num_bars} bars at {grid.tempo_bpm():.1f} BPM")
        return {"FINISHED"}


class MACHINEDANCING_OT_halve_tempo(_BeatMarkerCorrection, bpy.types.Operator):
    """Half the tempo of the beat markers: keep beats 1 and 3 of every bar, two bars become one"""

    bl_idname = "machinedancing.halve_tempo"
    bl_label = "Half Tempo"

    def edit(self, grid, context, zero_frame):
        from ..core.music.beat_edits import halve_tempo

        return halve_tempo(grid)


class MACHINEDANCING_OT_double_tempo(_BeatMarkerCorrection, bpy.types.Operator):
    """Double the tempo of the beat markers: a beat between every two, every bar becomes two"""

    bl_idname = "machinedancing.double_tempo"
    bl_label = "Double Tempo"

    def edit(self, grid, context, zero_frame):
        from ..core.music.beat_edits import double_tempo

        return double_tempo(grid)


class MACHINEDANCING_OT_shift_bars(_BeatMarkerCorrection, bpy.types.Operator):
    """Move the bar starts of the beat markers by a beat (the markers' names follow)"""

    bl_idname = "machinedancing.shift_bars"
    bl_label = "Shift Bar Starts"

    beats: IntProperty(name="Beats", default=1, min=-3, max=3,
                       description="How many beats later (positive) or earlier (negative) the bars start")
    from_current_frame: BoolProperty(name="From the current frame", default=False,
                                     description="Only the bar starts from the current frame on")

    def edit(self, grid, context, zero_frame):
        from ..core.music.beat_edits import shift_bars

        return shift_bars(grid, self.beats, from_time=self.playhead_time(context, zero_frame))


class MACHINEDANCING_OT_shift_half_beat(_BeatMarkerCorrection, bpy.types.Operator):
    """Move the beat markers half a beat (the tracker sat on the off-beat); the bars move with them"""

    bl_idname = "machinedancing.shift_half_beat"
    bl_label = "Shift Beats by Half a Beat"

    direction: IntProperty(name="Direction", default=1, min=-1, max=1,
                           description="Half a beat later (1) or earlier (-1)")
    from_current_frame: BoolProperty(name="From the current frame", default=True,
                                     description="Only the beats from the current frame on")

    def edit(self, grid, context, zero_frame):
        from ..core.music.beat_edits import shift_half_beat

        return shift_half_beat(grid, self.direction, from_time=self.playhead_time(context, zero_frame))


class MACHINEDANCING_OT_generate_dance(bpy.types.Operator):
    """Generate a dance for the music on the armature, following the beat markers, in a new action"""

    bl_idname = "machinedancing.generate_dance"
    bl_label = "Generate Dance"
    bl_options = _UNDO

    def execute(self, context):
        scene = context.scene
        settings = scene.machinedancing
        try:
            from ..core import pipeline
            from ..core.motion.keyreduce import Tolerance
            from .pose_keyframes import write_pose_keyframes

            obj = target_armature(context)
            bone_map = bone_map_for(obj)
            bone_map.check(obj.name)
            with music_source(context) as (path, zero_frame, song):
                fps = markers.scene_fps(scene)
                grid = markers.markers_to_grid(scene, zero_frame, fps)
                first, last = dance_frame_range(context)
                model = model_argument(context)
                with progress_reporter(context) as progress:
                    dance = pipeline.generate_dance(path, beats=grid, model=model, fps=fps, seed=settings.seed,
                                                    variation=settings.variation,
                                                    beat_accent=settings.beat_accent,
                                                    direction=direction_of(settings),
                                                    progress=lambda f, m="": progress(0.9 * f, m))
                    pose = np.asarray(dance.pose, dtype=float)
                    i0 = max(0, int(round(first - zero_frame)))
                    i1 = min(pose.shape[0] - 1, int(round(last - zero_frame)))
                    if i1 <= i0:
                        raise UserInputError(f"frames {first}-{last} lie outside the song (it plays from frame "
                                             f"{zero_frame:g} for {pose.shape[0] / fps:.1f} s); move the markers "
                                             "or the sound strip")
                    progress(0.92, "writing keys" + (" (reducing)" if settings.key_density == "REDUCED" else ""))
                    leave_edit_mode(context, obj)
                    tolerance = Tolerance(rotation_deg=settings.key_rotation_tolerance,
                                          position=settings.key_position_tolerance)
                    tracks: dict = {}
                    action = write_pose_keyframes(
                        obj, pose[i0:i1 + 1], frame_start=int(round(zero_frame)) + i0,
                        density=settings.key_density, fps=fps, grid=grid, time_offset=i0 / fps,
                        tolerance=tolerance, action_name=song, bone_map=bone_map,
                        contacts=None if dance.feet is None else dance.feet.contacts[i0:i1 + 1],
                        keyed_tracks=tracks)
                    direction_stored = store_dance_plan(obj, action, dance, path, model, settings, tolerance,
                                                        tracks, zero_frame, i0, fps)
        except Exception as exc:
            return _fail(self, exc)
        settings.sections = sections_text(dance)
        if direction_stored:
            markers.mark_locked_bars(scene, ())           # a new dance: no bar of it is locked
        keys = _rotation_keys(action, obj)
        seconds = max(i1 - i0, 1) / fps
        self.report({"INFO"}, f"{obj.name}: new action {action.name!r}, frames "
                              f"{int(round(zero_frame)) + i0}-{int(round(zero_frame)) + i1}, "
                              f"{keys} bone keys ({keys / max(len(bone_map.bones), 1) / seconds:.1f} per bone "
                              "per second)" + ("" if direction_stored else "; at this frame rate or key "
                                               "density it cannot be directed bar by bar (needs 30 fps, reduced keys)"))
        return {"FINISHED"}


def store_dance_plan(obj, action, dance, path, model, settings, tolerance, tracks, zero_frame, i0, fps) -> bool:
    """Keep the dance's plan and keyed tracks on ``action`` (``directing``) so that it can be directed bar by
    bar; False where it cannot be (not 30 fps, not reduced keys, a song time 0 between frames)."""
    from ..core import directing as core_directing
    from ..core.model.dance_plan import file_digest
    from ..core.pipeline import resolve_model
    from . import directing
    from .pose_keyframes import reduced_tolerance
    from .retarget import Retarget, RigRest

    if abs(fps - 30.0) > 1e-9 or settings.key_density != "REDUCED" or abs(zero_frame - round(zero_frame)) > 1e-6:
        return False
    the_model = resolve_model(model)
    retarget = Retarget(RigRest.from_object(obj), bone_map_for(obj))
    plan_settings = core_directing.settings_of(
        seed=settings.seed, variation=settings.variation, beat_accent=dance.beat_accent,
        tolerance=reduced_tolerance(tolerance, retarget), ik_legs=any("ＩＫ" in n for n in tracks),
        direction=direction_of(settings))
    plan_settings["leg_fk"] = "planted"           # (the legs' FK keys are the planted legs, as written here)
    plan = core_directing.plan_of_dance(dance, the_model, file_digest(path), plan_settings)
    directing.store_direction(action, plan, tracks, int(round(zero_frame)), i0)
    return True


def direction_of(settings):
    """The ``song_plan.Direction`` of the panel's "The music directs" settings."""
    from ..core.model.song_plan import Direction

    return Direction(follow_repeats=settings.follow_repeats, repeat_mode=settings.repeat_mode.lower(),
                     follow_energy=settings.follow_energy)


def sections_text(dance) -> str:
    """``A 1–8 · B 9–16 · …``: the dance's song sections, bars numbered as the beat markers number them."""
    structure = dance.plan.structure if dance.plan is not None else None
    if structure is None:
        return ""
    return structure.describe(dance.grid.first_bar_from(0.0))


def _rotation_keys(action, obj) -> int:
    """Keys on the action's rotation W curves: one per bone key."""
    from .keyframes import action_fcurves

    fcurves = action_fcurves(action, obj)
    if fcurves is None:
        return 0
    return sum(len(fc.keyframe_points) for fc in fcurves
               if fc.data_path.endswith("rotation_quaternion") and fc.array_index == 0)


class MACHINEDANCING_OT_train_model(bpy.types.Operator):
    """Train a model from a folder of VMD dances (with songs of the same name) or a training manifest (.toml)"""

    bl_idname = "machinedancing.train_model"
    bl_label = "Train Model"
    bl_options = {"REGISTER"}

    directory: StringProperty(name="Folder", subtype="DIR_PATH",
                              description="Folder of VMD dances (and songs of the same stem) to train from")
    manifest: StringProperty(name="Manifest", subtype="FILE_PATH", options={"SKIP_SAVE"},
                             description="Training manifest (.toml) to train from instead of the folder")
    filepath: StringProperty(name="Model file", subtype="FILE_PATH",
                             description="Where to save the model (default: model.npz beside the dances); "
                                         "a .toml file chosen here is the training manifest")
    filter_glob: StringProperty(default="*.toml", options={"HIDDEN"})
    use_after: BoolProperty(name="Use it", default=True, description="Select the new model in the panel")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def draw(self, context):
        layout = self.layout
        layout.label(text="Open a folder of dances,")
        layout.label(text="or select a manifest (.toml)")
        layout.prop(self, "use_after")

    def training_source(self) -> tuple[Path, Path]:
        """(manifest file or folder to train from, model file to write).

        The file dialog sets ``directory`` to the open folder and ``filepath`` to the
        selected file: a .toml file there is the manifest, another name the model file.

        Raises:
            UserInputError: no such folder or manifest.
        """
        chosen = self.filepath
        chosen_file = bool(chosen) and not chosen.endswith(("/", "\\"))   # the dialog gives "folder/" for none
        is_manifest = chosen_file and Path(chosen).suffix.lower() == ".toml"
        manifest = self.manifest or (chosen if is_manifest else "")
        folder = Path(bpy.path.abspath(self.directory)) if self.directory else None
        if not manifest and folder is not None and folder.is_file():
            manifest = self.directory          # directory=<a manifest>, as scripts may pass it
        if manifest:
            source = Path(bpy.path.abspath(manifest))
            if not source.is_file():
                raise UserInputError(f"{source}: no such training manifest; choose a .toml manifest "
                                     "or a folder of VMD dances (and songs)")
        elif folder is None:
            raise UserInputError("no folder or manifest chosen; choose a folder of VMD dances (and songs) "
                                 "or a training manifest (.toml)")
        elif not folder.is_dir():
            raise UserInputError(f"{folder}: no such folder; choose a folder of VMD dances (and songs)")
        else:
            source = folder
        if chosen_file and not is_manifest:
            out = Path(bpy.path.abspath(chosen))
        else:
            out = (source if source.is_dir() else source.parent) / "model.npz"
        return source, out

    def execute(self, context):
        try:
            from ..core import pipeline

            source, out = self.training_source()
            with progress_reporter(context) as progress:
                model, summary = pipeline.train(source, progress=lambda f, m="": progress(0.95 * f, m))
                progress(0.97, f"saving {out.name}")
                model.save(out)
        except Exception as exc:
            return _fail(self, exc)
        if self.use_after:
            settings = context.scene.machinedancing
            settings.model_source = "FILE"
            settings.model_file = str(out)
        self.report({"INFO"}, f"trained {out} from {source}")
        return {"FINISHED"}


class MACHINEDANCING_OT_auto_map_bones(bpy.types.Operator):
    """Find the armature's bones by name and store the mapping so it can be edited in the panel"""

    bl_idname = "machinedancing.auto_map_bones"
    bl_label = "Auto-map Bones"
    bl_options = _UNDO

    def execute(self, context):
        from .retarget import auto_map

        try:
            obj = target_armature(context)
        except Exception as exc:
            return _fail(self, exc)
        bone_map = auto_map(obj.data.bones.keys())
        store_bone_map(obj, bone_map)
        missing = bone_map.missing_required
        if missing:
            self.report({"WARNING"}, f"{obj.name}: pick the required bone(s) {', '.join(missing)} by hand")
        else:
            self.report({"INFO"}, f"{obj.name}: {len(bone_map.bones)} bones mapped ({bone_map.family})")
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(MACHINEDANCING_OT_import_vmd.bl_idname, text="MMD Dance (.vmd) [MachineDancing]")


def menu_import_capture(self, context):
    self.layout.operator(MACHINEDANCING_OT_import_bvh.bl_idname, text="Motion capture (.bvh) [MachineDancing]")


def menu_export(self, context):
    self.layout.operator(MACHINEDANCING_OT_export_vmd.bl_idname, text="MMD Dance (.vmd) [MachineDancing]")


classes = (MACHINEDANCING_OT_create_armature, MACHINEDANCING_OT_import_vmd, MACHINEDANCING_OT_import_bvh,
           MACHINEDANCING_OT_export_vmd,
           MACHINEDANCING_OT_detect_beats, MACHINEDANCING_OT_halve_tempo, MACHINEDANCING_OT_double_tempo,
           MACHINEDANCING_OT_shift_bars, MACHINEDANCING_OT_shift_half_beat, MACHINEDANCING_OT_generate_dance,
           MACHINEDANCING_OT_train_model, MACHINEDANCING_OT_auto_map_bones)


def register_menus() -> None:
    bpy.types.TOPBAR_MT_file_import.append(menu_import)
    bpy.types.TOPBAR_MT_file_import.append(menu_import_capture)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister_menus() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    bpy.types.TOPBAR_MT_file_import.remove(menu_import_capture)
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
