# SPDX-License-Identifier: GPL-3.0-or-later
"""What the operators share: the target armature, the music and the model they read from the
scene, progress reporting, output paths, and reporting bad input (:mod:`.operators`)."""
from __future__ import annotations

import contextlib
import tempfile
import traceback
from pathlib import Path

import bpy

from ..core.errors import AudioError, BeatGridError, ModelFileError, UserInputError
from . import markers
from .properties import sound_strips


@contextlib.contextmanager
def progress_reporter(context):
    """Yield ``progress(fraction, message)`` driving the window manager's progress indicator."""
    wm = context.window_manager
    wm.progress_begin(0, 1000)
    last = [-1]

    def progress(fraction: float, message: str = "") -> None:
        step = int(max(0.0, min(1.0, float(fraction))) * 1000)
        if step != last[0]:
            last[0] = step
            wm.progress_update(step)
        if message:
            print(f"MachineDancing: {int(100 * fraction):3d}% {message}", flush=True)

    try:
        yield progress
    finally:
        wm.progress_end()


def target_armature(context):
    """The armature to work on: the panel's target, else the active object if it is an armature."""
    settings = context.scene.machinedancing
    obj = settings.target
    if obj is not None and obj.type == "ARMATURE" and obj.name in context.scene.objects:
        return obj
    obj = _armature_of(context.active_object)
    if obj is not None:
        return obj
    raise UserInputError("no armature selected: select an armature, pick one in the MachineDancing panel, "
                         "or press Create standard armature")


def leave_edit_mode(context, obj) -> None:
    """Bones edited in Edit Mode reach ``armature.bones`` only on leaving it: go to Object Mode."""
    if obj is not None and obj.mode == "EDIT":
        with context.temp_override(active_object=obj, object=obj):
            bpy.ops.object.mode_set(mode="OBJECT")


def _armature_of(obj):
    """``obj`` if it is an armature, else the armature it is parented to (a mannequin, a body mesh)."""
    while obj is not None:
        if obj.type == "ARMATURE":
            return obj
        obj = obj.parent
    return None


def active_armature_or_none(context):
    """The active armature, or the armature of the active object's parents, or None."""
    return _armature_of(context.active_object)


def chosen_sound_strips(scene) -> list:
    """The sound strips the panel's music comes from: the one it names, else all of them."""
    settings = scene.machinedancing
    strips = sound_strips(scene)
    if settings.sound_strip:
        return [s for s in strips if s.name == settings.sound_strip]
    return strips


def song_start_frame(context) -> float:
    """The frame at which song time 0 plays, as the panel's music says (the scene's first frame when
    no music is chosen yet): what beat marker names count bars from."""
    scene = context.scene
    settings = scene.machinedancing
    if settings.music_source == "STRIP":
        strips = chosen_sound_strips(scene)
        return float(min(s.frame_start for s in strips)) if strips else float(scene.frame_start)
    return float(settings.audio_start_frame)


@contextlib.contextmanager
def music_source(context):
    """Yield (audio file, frame at which its time 0 plays, song name) from the panel's music settings.

    A context manager: a sound packed into the .blend is written to a temporary
    file for the block, and removed when it ends (also on failure).

    Raises:
        AudioError: no sound strip / no file, or a file that does not exist.
    """
    scene = context.scene
    settings = scene.machinedancing
    if settings.music_source == "STRIP":
        strips = chosen_sound_strips(scene)
        if settings.sound_strip and not strips:
            raise AudioError(f"no sound strip named {settings.sound_strip!r} in the Video Sequencer; "
                             "pick another strip or choose an audio file in the MachineDancing panel")
        if not strips:
            raise AudioError("no audio: add a sound strip to the Video Sequencer, or choose an audio file "
                             "in the MachineDancing panel")
        strip = min(strips, key=lambda s: s.frame_start)
        sound = strip.sound
        if sound is None:
            raise AudioError(f"sound strip {strip.name!r} has no sound; load a song into it")
        with sound_file(sound) as path:
            yield path, float(strip.frame_start), Path(sound.filepath).stem or strip.name
        return
    if not settings.audio_file:
        raise AudioError("no audio file chosen: choose a song in the MachineDancing panel, or use a sound strip")
    path = Path(bpy.path.abspath(settings.audio_file))
    if not path.is_file():
        raise AudioError(f"{path}: no such audio file; choose an existing song in the MachineDancing panel")
    yield path, float(settings.audio_start_frame), path.stem


@contextlib.contextmanager
def sound_file(sound):
    """Yield the audio file of a ``bpy.types.Sound``: its own file, or, for a sound packed
    into the .blend, a copy in a temporary folder that is removed when the block ends.

    Raises:
        AudioError: an unpacked sound whose file is missing.
    """
    if sound.packed_file is not None:
        name = Path(bpy.path.basename(sound.filepath)).name
        if not Path(name).suffix:
            name = (name or "packed sound") + ".wav"
        with tempfile.TemporaryDirectory(prefix="machinedancing-sound-") as folder:
            path = Path(folder) / name
            path.write_bytes(sound.packed_file.data)
            yield path
        return
    path = Path(bpy.path.abspath(sound.filepath, library=sound.library))
    if not path.is_file():
        raise AudioError(f"{path}: the sound strip's file is missing; relink the sound or choose an audio file")
    yield path


def model_argument(context):
    """None for the bundled model, else the chosen model file (checked to exist)."""
    settings = context.scene.machinedancing
    if settings.model_source == "BUNDLED":
        return None
    if not settings.model_file:
        raise ModelFileError("no model file chosen: choose a .npz model in the MachineDancing panel, "
                             "or use the bundled model")
    path = Path(bpy.path.abspath(settings.model_file))
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file; choose a model trained with Train model")
    return path


def dance_frame_range(context) -> tuple[int, int]:
    """(first, last) scene frame to dance: the markers' range, or the panel's range."""
    settings = context.scene.machinedancing
    if settings.use_marker_range:
        rng = markers.marker_frame_range(context.scene)
        if rng is None:
            raise BeatGridError("no beat markers on the timeline: press Detect beats, or add markers")
        return rng
    if settings.frame_end <= settings.frame_start:
        raise UserInputError(f"the frame range {settings.frame_start}-{settings.frame_end} is empty; "
                             "make End larger than Start")
    return settings.frame_start, settings.frame_end


def output_file(filepath: str, what: str) -> Path:
    """The file an operator writes: a path that is not empty and not a folder.

    Raises:
        UserInputError: no file name, or the name of an existing folder.
    """
    if not filepath:
        raise UserInputError(f"no file name given; choose where to write the {what}")
    path = Path(bpy.path.abspath(filepath))
    if path.is_dir():
        raise UserInputError(f"{path}: is a folder; choose a file name for the {what} inside it")
    return path


def _fail(op, exc: Exception) -> set:
    if isinstance(exc, UserInputError):
        op.report({"ERROR"}, str(exc))
    elif isinstance(exc, OSError):   # the file system refused (permissions, a full disk, a file for a folder)
        name = exc.filename2 or exc.filename
        op.report({"ERROR"}, (f"{name}: " if name else "") + f"{exc.strerror or exc}; "
                             "check the path and its permissions, or choose another file")
    else:
        traceback.print_exc()
        op.report({"ERROR"}, f"MachineDancing failed ({type(exc).__name__}: {exc}); this is a bug, "
                             "see the system console")
    return {"CANCELLED"}


def run_import(op, context, importer, **options):
    """Run ``importer(op.filepath, armature, context=, progress=, **options)`` onto the active armature
    (None: the importer makes a standard one); a failure is reported on ``op`` and gives None."""
    try:
        target = active_armature_or_none(context)
        leave_edit_mode(context, target)
        with progress_reporter(context) as progress:
            return importer(op.filepath, target, context=context, progress=progress, **options)
    except Exception as exc:
        _fail(op, exc)
        return None
