# SPDX-License-Identifier: GPL-3.0-or-later
"""Preview renders of a dancing armature: Workbench PNG frames, an MP4, a contact sheet.

The pieces, each usable on its own:

- :mod:`.preview_framing`: the meshes an armature moves (or a stick figure for a bare
  armature), where they go over the dance, and a camera that sees all of it.
- :func:`preview_frames` picks the scene frames a preview renders (a frame step, so the
  preview may use a lower frame rate than the scene).
- :func:`setup_workbench` sets Workbench solid shading, a floor and the output
  size; :func:`render_frames` renders PNG frames (an animation render with a
  frame step).
- :mod:`.preview_media`: the MP4 (with the song muxed in, in sync) and the contact sheet.
- :func:`render_preview` does all of it for one armature.

Everything is written atomically (temporary names, renamed at the end), so a
failure leaves no half-written MP4 or frame folder.  These functions change the
scene's render settings and camera (a preview camera object is added); they are
meant for preview scenes and headless scripts.
"""
from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from .preview_framing import (action_frame_range, animated_points, ensure_stick_figure, first_sound_strip,
                              frame_camera, sample_frames)
from .preview_media import _set_image_format, audio_supported, encode_mp4, write_contact_sheet

FLOOR_NAME = "MachineDancing Preview Floor"

#: Object colours (linear RGBA) used by Workbench's "Object" colour mode.
DANCER_COLOR = (0.95, 0.42, 0.08, 1.0)   # saturated orange: easy to tell from floor and sky
FLOOR_COLOR = (0.75, 0.75, 0.75, 1.0)
BACKGROUND_COLOR = (0.80, 0.83, 0.88)    # world colour, seen where nothing is


@dataclass
class PreviewSettings:
    """How a preview is rendered.

    ``fps`` is the preview's frame rate: every ``round(scene_fps / fps)``-th
    scene frame is rendered and the MP4 plays at ``scene_fps / step``, so it
    stays in sync with the song.  ``frame_start``/``frame_end`` default to the
    armature action's range; ``max_seconds`` cuts the preview short.
    """

    resolution: tuple[int, int] = (320, 240)
    fps: float = 10.0
    frame_start: int | None = None
    frame_end: int | None = None
    max_seconds: float | None = None
    margin: float = 0.06            # free border on each side, as a fraction of the frame
    yaw_degrees: float = 20.0       # camera turned from straight ahead (the dancer faces -Y)
    elevation_degrees: float = 8.0
    lens_mm: float = 50.0
    floor: bool = True
    shadows: bool = True
    write_mp4: bool = True
    write_frames: bool = True
    sheet_count: int = 12
    sheet_columns: int = 4
    sheet_scale: float = 0.5         # each tile's size relative to a frame


@dataclass
class PreviewResult:
    """What :func:`render_preview` wrote: paths (``None`` when not asked for) and figures."""

    frames: list[Path] = field(default_factory=list)   # PNG frames (kept only if asked)
    scene_frames: list[int] = field(default_factory=list)
    mp4: Path | None = None
    mp4_has_audio: bool = False
    contact_sheet: Path | None = None
    seconds_per_frame: float = 0.0
    fps: float = 0.0
    warnings: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- objects


# --------------------------------------------------------------------------- frames & bounds


def preview_frames(frame_start: int, frame_end: int, scene_fps: float, settings: PreviewSettings,
                   anchor: float | None = None) -> tuple[list[int], int]:
    """The scene frames a preview renders, and the step between them.

    Frames lie on ``anchor + k * step`` (the song's start when there is one), so
    each preview frame is an exact MP4 frame time of the song.  Returns
    ``(frames, step)``.
    """
    if frame_end < frame_start:
        raise ValueError(f"empty frame range {frame_start}..{frame_end}")
    step = max(1, int(round(scene_fps / settings.fps))) if settings.fps > 0 else 1
    if settings.max_seconds is not None:
        frame_end = min(frame_end, frame_start + max(1, int(round(settings.max_seconds * scene_fps))) - 1)
    anchor = frame_start if anchor is None else int(round(anchor))
    first = anchor + step * math.ceil((frame_start - anchor) / step)
    frames = list(range(first, frame_end + 1, step))
    if not frames:
        frames = [frame_start]
    return frames, step


# --------------------------------------------------------------------------- camera


# --------------------------------------------------------------------------- render settings

def setup_workbench(scene, settings: PreviewSettings, meshes, floor_height: float | None = None,
                    floor_size: float = 10.0, floor_centre: tuple[float, float] = (0.0, 0.0)) -> None:
    """Workbench solid shading, object colours, an optional floor, PNG output at the preview size."""
    width, height = settings.resolution
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise ValueError(f"preview resolution {width}x{height}: use even sizes of at least 16 pixels")
    render = scene.render
    render.engine = "BLENDER_WORKBENCH"
    render.resolution_x, render.resolution_y = width, height
    render.resolution_percentage = 100
    render.film_transparent = False
    render.use_file_extension = True
    _set_image_format(render.image_settings, "PNG")
    render.image_settings.color_mode = "RGB"
    with contextlib.suppress(AttributeError, TypeError):
        scene.display.render_aa = "FXAA"
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.color_type = "OBJECT"
    shading.show_shadows = settings.shadows
    shading.show_cavity = False
    shading.show_object_outline = False
    shading.show_specular_highlight = False
    with contextlib.suppress(AttributeError, TypeError):
        scene.view_settings.view_transform = "Standard"
    if scene.world is None:
        scene.world = bpy.data.worlds.new("MachineDancing Preview World")
    scene.world.color = BACKGROUND_COLOR
    for obj in meshes:
        obj.color = DANCER_COLOR
    floor = bpy.data.objects.get(FLOOR_NAME)
    if settings.floor and floor_height is not None:
        if floor is None:
            mesh = bpy.data.meshes.new(FLOOR_NAME)
            s = 0.5
            mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
            floor = bpy.data.objects.new(FLOOR_NAME, mesh)
        if floor.name not in scene.collection.objects:
            scene.collection.objects.link(floor)
        floor.location = (floor_centre[0], floor_centre[1], floor_height)
        floor.scale = (floor_size, floor_size, 1.0)
        floor.color = FLOOR_COLOR
        floor.hide_render = False
    elif floor is not None:
        floor.hide_render = True


def render_frames(scene, frames: list[int], directory: Path) -> list[Path]:
    """Render ``frames`` (evenly stepped scene frames) as PNGs ``frame_NNNN.png`` into ``directory``.

    One animation render with a frame step (faster than one render per frame);
    the scene's frame range and current frame are restored.  Returns the PNG
    paths in frame order.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    if any(b - a != step for a, b in zip(frames, frames[1:])):
        raise ValueError("render_frames needs evenly stepped frames")
    saved = (scene.frame_start, scene.frame_end, scene.frame_step, scene.frame_current, scene.render.filepath)
    try:
        scene.frame_start, scene.frame_end, scene.frame_step = frames[0], frames[-1], step
        scene.render.filepath = str(directory / "frame_####")
        bpy.ops.render.render(animation=True, scene=scene.name)
    finally:
        (scene.frame_start, scene.frame_end, scene.frame_step, current, scene.render.filepath) = saved
        scene.frame_set(current)
    paths = [directory / f"frame_{f:04d}.png" for f in frames]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise RuntimeError(f"Blender did not write the frames {', '.join(missing[:3])} into {directory}")
    return paths


# --------------------------------------------------------------------------- MP4


# --------------------------------------------------------------------------- images


# --------------------------------------------------------------------------- all together

def render_preview(scene, armature, out_dir, *, stem: str = "preview", settings: PreviewSettings | None = None,
                   audio_path=None, audio_start_frame: float | None = None, progress=None) -> PreviewResult:
    """Render ``armature``'s dance: PNG frames, an MP4 (song muxed in), a contact sheet.

    Writes into ``out_dir``: ``{stem}_frames/frame_NNNN.png`` (when
    ``settings.write_frames``), ``{stem}.mp4`` (when ``settings.write_mp4``)
    and ``{stem}_sheet.png`` (when ``settings.sheet_count > 0``).
    ``audio_path`` defaults to the scene's first sound strip, whose start frame
    is the song's time 0 (else ``audio_start_frame``, else scene frame 1).
    ``progress(fraction, message)`` is called between the steps.
    """
    settings = settings or PreviewSettings()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = progress or (lambda fraction, message: None)
    scene_fps = scene.render.fps / scene.render.fps_base

    warnings: list[str] = []
    strip = first_sound_strip(scene)
    if audio_path is None and strip is not None and getattr(strip, "sound", None) is not None:
        audio_path = Path(bpy.path.abspath(strip.sound.filepath, library=strip.sound.library))
        audio_start_frame = float(strip.frame_start)
        if not audio_path.is_file():
            warnings.append(f"the sound strip's song {audio_path} is missing: the MP4 has no audio "
                            "(relink the sound, or give the song with --audio)")
            audio_path = None
    if audio_path is not None and audio_start_frame is None:
        audio_start_frame = float(strip.frame_start) if strip is not None else 1.0
    if audio_path is not None and settings.write_mp4 and not audio_supported():
        warnings.append("this Blender has no audio support (the PyPI bpy 4.2 module): the MP4 has no audio")

    lo, hi = action_frame_range(armature, scene)
    if settings.frame_start is not None:
        lo = settings.frame_start
    if settings.frame_end is not None:
        hi = settings.frame_end
    frames, step = preview_frames(lo, hi, scene_fps, settings,
                                  anchor=audio_start_frame if audio_path is not None else None)

    report(0.02, "framing the dancer")
    meshes = ensure_stick_figure(armature, scene)
    points = animated_points(scene, meshes, sample_frames(frames))
    flat = points.reshape(-1, 3)
    frame_camera(scene, flat, settings.resolution, margin=settings.margin, yaw_degrees=settings.yaw_degrees,
                 elevation_degrees=settings.elevation_degrees, lens_mm=settings.lens_mm)
    extent = float(np.max(flat.max(axis=0) - flat.min(axis=0)))
    setup_workbench(scene, settings, meshes, floor_height=float(flat[:, 2].min()), floor_size=extent * 400.0,
                    floor_centre=(float(flat[:, 0].mean()), float(flat[:, 1].mean())))

    result = PreviewResult(scene_frames=frames, fps=scene_fps / step, warnings=warnings)
    frames_dir = out_dir / f"{stem}_frames"
    work = Path(tempfile.mkdtemp(prefix=f".{stem}_frames.", dir=out_dir))
    try:
        report(0.05, f"rendering {len(frames)} frames")
        import time
        t0 = time.perf_counter()
        rendered = render_frames(scene, frames, work)
        result.seconds_per_frame = (time.perf_counter() - t0) / len(frames)
        if settings.write_mp4:
            report(0.80, "encoding the MP4")
            mp4 = out_dir / f"{stem}.mp4"
            offset = 0.0 if audio_path is None else (frames[0] - audio_start_frame) / scene_fps
            result.mp4_has_audio = encode_mp4(rendered, mp4, fps=scene_fps / step, resolution=settings.resolution,
                                              audio_path=audio_path, audio_offset_seconds=offset)
            result.mp4 = mp4
        if settings.sheet_count > 0:
            report(0.92, "writing the contact sheet")
            sheet = out_dir / f"{stem}_sheet.png"
            write_contact_sheet(rendered, sheet, count=settings.sheet_count, columns=settings.sheet_columns,
                                scale=settings.sheet_scale)
            result.contact_sheet = sheet
        if settings.write_frames:
            _replace_directory(work, frames_dir)
            result.frames = [frames_dir / p.name for p in rendered]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    report(1.0, "preview written")
    return result


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _replace_directory(new: Path, target: Path) -> None:
    """Move ``new`` onto ``target``, replacing an older ``target`` only once ``new`` is complete."""
    os.chmod(new, 0o777 & ~_current_umask())
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(target, old)
    os.replace(new, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
