# SPDX-License-Identifier: GPL-3.0-or-later
"""A preview's video and pictures: the MP4 (with the song), PNG files, the contact sheet.

- :func:`encode_mp4` turns the PNG frames into an H.264 MP4 through Blender's
  own FFmpeg output (a temporary scene whose sequencer holds the frames as an
  image strip and the song as a sound strip, so the song is muxed in, in sync).
- :func:`write_contact_sheet` tiles evenly spaced frames into one PNG.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import bpy
import numpy as np

from ..core.errors import AudioError
from ..core.fileio import atomic_output


def _set_image_format(image_settings, file_format: str) -> None:
    """Set an output format; Blender 5.0 first wants the media type (image or video)."""
    if hasattr(image_settings, "media_type"):
        image_settings.media_type = "VIDEO" if file_format == "FFMPEG" else "IMAGE"
    image_settings.file_format = file_format


def audio_supported() -> bool:
    """Whether this Blender can read sound files (the PyPI bpy 4.2 module is built without audaspace)."""
    return bool(getattr(bpy.app.build_options, "audaspace", True))


def encode_mp4(frame_paths: list[Path], mp4_path: Path, *, fps: float, resolution: tuple[int, int],
               audio_path: Path | None = None, audio_offset_seconds: float = 0.0) -> bool:
    """Encode PNG frames as an H.264 MP4 with Blender's FFmpeg output, muxing in ``audio_path``.

    ``fps`` is the frames' rate; ``audio_offset_seconds`` is the song time of
    the first frame (the song is trimmed to start there).  The MP4 is written
    to a temporary name and renamed.  Returns whether audio was muxed in
    (False when none was given, or this build has no audio support).
    """
    if not frame_paths:
        raise ValueError("no frames to encode")
    mp4_path = Path(mp4_path)
    mp4_path.parent.mkdir(parents=True, exist_ok=True)
    scene = bpy.data.scenes.new("MachineDancing MP4")
    loaded_images_before = set(bpy.data.images)
    loaded_sounds_before = set(bpy.data.sounds)
    with_audio = False
    try:
        with atomic_output(mp4_path, suffix=".mp4") as tmp:
            render = scene.render
            render.resolution_x, render.resolution_y = resolution
            render.resolution_percentage = 100
            fps_int, fps_base = _fps_fraction(fps)
            render.fps, render.fps_base = fps_int, fps_base
            editor = scene.sequence_editor_create()
            strips = editor.strips if hasattr(editor, "strips") else editor.sequences
            first = Path(frame_paths[0])
            image = strips.new_image("frames", str(first), 2, 1)
            image.directory = str(first.parent) + os.sep
            for p in frame_paths[1:]:
                if Path(p).parent != first.parent:
                    raise ValueError("encode_mp4 needs all frames in one folder")
                image.elements.append(Path(p).name)
            scene.frame_start, scene.frame_end = 1, len(frame_paths)
            if audio_path is not None and audio_supported():
                start = 1 - audio_offset_seconds * fps
                try:
                    sound = strips.new_sound("song", str(audio_path), 1, 1)
                except RuntimeError as exc:
                    raise AudioError(f"{audio_path}: Blender cannot read this song "
                                     f"({str(exc).strip().splitlines()[0]}); give a wav, flac, ogg or mp3") from None
                if sound.sound is None or int(getattr(sound.sound, "samplerate", 1) or 0) <= 0:
                    raise AudioError(f"{audio_path}: Blender cannot read this song (no audio stream found); "
                                     "give a wav, flac, ogg or mp3")
                sound.frame_start = start
                sound.sound.use_memory_cache = True   # decoded once, not re-read for every frame
                source_rate = int(getattr(sound.sound, "samplerate", 0) or 44100)
                with_audio = True
            render.use_sequencer = True
            render.use_compositing = False
            _set_image_format(render.image_settings, "FFMPEG")
            ffmpeg = render.ffmpeg
            ffmpeg.format = "MPEG4"
            ffmpeg.codec = "H264"
            ffmpeg.constant_rate_factor = "MEDIUM"
            ffmpeg.ffmpeg_preset = "GOOD"
            ffmpeg.gopsize = max(1, int(round(fps)))
            if with_audio:
                ffmpeg.audio_codec = "AAC"
                ffmpeg.audio_bitrate = 128
                # The song's own rate: no resampling while muxing (AAC takes 8-96 kHz).
                ffmpeg.audio_mixrate = min(max(source_rate, 8000), 96000)
                ffmpeg.audio_channels = "STEREO"
            else:
                ffmpeg.audio_codec = "NONE"
            render.use_file_extension = False
            render.filepath = str(tmp)
            bpy.ops.render.render(animation=True, scene=scene.name)
            if tmp.is_file() and tmp.stat().st_size == 0:
                raise RuntimeError(f"Blender's FFmpeg output wrote nothing for {mp4_path}")
    finally:
        bpy.data.scenes.remove(scene)
        for img in set(bpy.data.images) - loaded_images_before:
            bpy.data.images.remove(img)
        for snd in set(bpy.data.sounds) - loaded_sounds_before:
            bpy.data.sounds.remove(snd)
    return with_audio


def _fps_fraction(fps: float) -> tuple[int, float]:
    """(fps, fps_base) with fps / fps_base == ``fps``; integer rates get base 1."""
    if fps <= 0:
        raise ValueError(f"frame rate {fps} must be positive")
    if abs(fps - round(fps)) < 1e-6:
        return int(round(fps)), 1.0
    numerator = max(1, int(math.ceil(fps)))
    return numerator, numerator / fps


def read_png(path) -> np.ndarray:
    """A PNG as ``(H, W, C)`` float32 in 0..1, top row first (C = 4: Blender gives RGBA)."""
    image = bpy.data.images.load(str(path), check_existing=False)
    try:
        width, height = image.size
        channels = image.channels
        pixels = np.empty(width * height * channels, np.float32)
        image.pixels.foreach_get(pixels)
    finally:
        bpy.data.images.remove(image)
    return pixels.reshape(height, width, channels)[::-1]


def write_png(path, pixels: np.ndarray) -> None:
    """Write ``pixels (H, W, 3|4)`` float 0..1, top row first, as an 8-bit PNG (atomically)."""
    path = Path(path)
    pixels = np.asarray(pixels, dtype=np.float32)
    height, width, channels = pixels.shape
    if channels == 3:
        pixels = np.concatenate([pixels, np.ones((height, width, 1), np.float32)], axis=2)
    image = bpy.data.images.new("MachineDancing PNG", width, height, alpha=False)
    try:
        with atomic_output(path, suffix=".png") as tmp:
            image.pixels.foreach_set(np.ascontiguousarray(pixels[::-1]).ravel())
            image.filepath_raw = str(tmp)
            image.file_format = "PNG"
            image.save()
    finally:
        bpy.data.images.remove(image)


def write_contact_sheet(frame_paths: list[Path], sheet_path: Path, *, count: int = 12, columns: int = 4,
                        scale: float = 0.5, gap: int = 4) -> tuple[int, int]:
    """Tile ``count`` evenly spaced frames (downscaled by ``scale``) into one PNG.

    Returns the sheet's ``(width, height)`` in pixels.
    """
    if not frame_paths:
        raise ValueError("no frames for a contact sheet")
    sheet_path = Path(sheet_path)
    sheet_path.parent.mkdir(parents=True, exist_ok=True)
    chosen = [frame_paths[i] for i in np.unique(np.linspace(0, len(frame_paths) - 1, max(1, count))
                                               .round().astype(int))]
    columns = max(1, min(columns, len(chosen)))
    rows = math.ceil(len(chosen) / columns)
    tiles = [_downscale(read_png(p)[..., :3], scale) for p in chosen]
    th, tw = tiles[0].shape[:2]
    sheet_w, sheet_h = columns * tw + (columns + 1) * gap, rows * th + (rows + 1) * gap
    sheet = np.full((sheet_h, sheet_w, 3), 0.12, np.float32)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        y0, x0 = gap + r * (th + gap), gap + c * (tw + gap)
        sheet[y0:y0 + th, x0:x0 + tw] = tile[:th, :tw]
    write_png(sheet_path, sheet)
    return sheet_w, sheet_h


def _downscale(pixels: np.ndarray, scale: float) -> np.ndarray:
    """Box-filter ``(H, W, C)`` by an integer factor near 1/scale (scale >= 1 keeps the size)."""
    factor = max(1, int(round(1.0 / scale))) if scale > 0 else 1
    if factor == 1:
        return pixels
    h, w = (pixels.shape[0] // factor) * factor, (pixels.shape[1] // factor) * factor
    blocks = pixels[:h, :w].reshape(h // factor, factor, w // factor, factor, -1)
    return blocks.mean(axis=(1, 3))
