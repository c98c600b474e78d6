# SPDX-License-Identifier: GPL-3.0-or-later
"""Preview renders: render_preview.py's frames show the dancer moving and inside the image,
the camera frames every point of the dance, the contact sheet tiles the frames, the MP4
carries the song (where this Blender has audio), and the preview's frames sit on the song's
frame times."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bpy

from dances import synthetic_pose
from machinedancing.blender import preview, preview_framing, preview_media
from machinedancing.blender.armature import create_standard_armature
from machinedancing.blender.pose_keyframes import write_pose_keyframes
from media import bounding_box, mp4_tracks, silhouette
from songs import add_sound_strip, write_song

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "blender_scripts" / "render_preview.py"


def _dancer(T: int = 60, seed: int = 3):
    obj = create_standard_armature(bpy.context)
    write_pose_keyframes(obj, synthetic_pose(T, seed=seed, amplitude=0.9), frame_start=1, action_name="test dance")
    return obj


def _run(args, tmp_path, timeout=600):
    env = dict(os.environ, NUMBA_CACHE_DIR=os.environ.get("NUMBA_CACHE_DIR", str(ROOT / ".cache" / "numba")))
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=timeout)


@pytest.fixture
def dance_blend(scene, tmp_path):
    """A saved .blend: the standard armature + mannequin dancing 60 frames, with a song when Blender has audio."""
    _dancer()
    if preview_media.audio_supported():
        write_song(tmp_path / "song.wav", bpm=120.0, bars=2)
        add_sound_strip(scene, tmp_path / "song.wav", frame_start=1)
    path = tmp_path / "dance.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def test_render_preview_script_frames_move_inside_the_image_and_sheet(dance_blend, tmp_path):
    out = tmp_path / "out"
    proc = _run([dance_blend, "-o", out, "--resolution", "128x96", "--fps", "6", "--sheet-count", "6",
                 "--sheet-columns", "3"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    frames = sorted((out / "dance_frames").glob("frame_*.png"))
    # 60 scene frames at 30 fps, every 5th frame from frame 1 (the song starts there).
    assert [int(p.stem.split("_")[1]) for p in frames] == list(range(1, 61, 5))
    images = [preview_media.read_png(p) for p in frames]
    for p, img in zip(frames, images):
        assert img.shape[:2] == (96, 128), p
        box = bounding_box(silhouette(img))
        assert box is not None, f"{p.name}: no dancer in the frame"
        top, bottom, left, right = box
        assert top >= 1 and left >= 1 and bottom <= 96 - 2 and right <= 128 - 2, (p.name, box)
        assert silhouette(img).sum() > 150, p.name          # a figure, not a stray pixel
    masks = [silhouette(img) for img in images]
    for a, b, name in zip(masks, masks[1:], [p.name for p in frames[1:]]):
        assert np.logical_xor(a, b).sum() > 20, f"the dancer does not move into {name}"
    pixel_change = [np.abs(a[..., :3] - b[..., :3]).mean() for a, b in zip(images, images[1:])]
    assert min(pixel_change) > 1e-3

    sheet = out / "dance_sheet.png"
    sheet_pixels = preview_media.read_png(sheet)
    gap = 4
    assert sheet_pixels.shape[:2] == (2 * 48 + 3 * gap, 3 * 64 + 4 * gap)
    for k in range(6):
        r, c = divmod(k, 3)
        tile = sheet_pixels[gap + r * (48 + gap):gap + r * (48 + gap) + 48, gap + c * (64 + gap):gap + c * (64 + gap) + 64]
        assert silhouette(tile).sum() > 20, f"contact sheet tile {k} shows no dancer"

    mp4 = out / "dance.mp4"
    tracks = dict(mp4_tracks(mp4))
    assert tracks["vide"] == pytest.approx(len(frames) / 6.0, abs=0.25)
    assert ("soun" in tracks) == preview_media.audio_supported()
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "temporary files left behind"


def test_render_preview_of_a_missing_file_fails_cleanly(tmp_path):
    proc = _run([tmp_path / "nothing.blend", "-o", tmp_path / "out"], tmp_path)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and "nothing.blend" in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_camera_sees_every_sampled_point_with_the_margin(scene):
    rng = np.random.default_rng(0)
    # A tall thin cloud off the origin and a wide flat one: both aspect cases of the fit.
    for points, resolution in (
            (rng.normal(size=(400, 3)) * (0.3, 0.2, 0.9) + (2.0, -1.0, 1.0), (320, 240)),
            (rng.normal(size=(400, 3)) * (1.5, 0.4, 0.2) + (-1.0, 3.0, 0.5), (240, 320))):
        scene.render.resolution_x, scene.render.resolution_y = resolution
        scene.render.resolution_percentage = 100
        margin = 0.08
        camera = preview_framing.frame_camera(scene, points, resolution, margin=margin, yaw_degrees=30.0,
                                      elevation_degrees=10.0)
        bpy.context.view_layer.update()
        px = preview_framing.project_points(scene, camera, points)
        w, h = resolution
        lo_x, hi_x = px[:, 0].min() / w, px[:, 0].max() / w
        lo_y, hi_y = px[:, 1].min() / h, px[:, 1].max() / h
        eps = 1e-3
        assert lo_x >= margin - eps and hi_x <= 1 - margin + eps and lo_y >= margin - eps and hi_y <= 1 - margin + eps
        # Tight: one axis reaches its margins (the camera is not needlessly far), and it is centred.
        assert min(lo_x, lo_y) == pytest.approx(margin, abs=0.01)
        assert lo_x + hi_x == pytest.approx(1.0, abs=0.01) and lo_y + hi_y == pytest.approx(1.0, abs=0.01)


def test_bounds_follow_the_animated_mesh(scene):
    obj = _dancer(T=40)
    meshes = preview_framing.dancer_meshes(obj)
    assert meshes, "the standard armature's mannequin is not found"
    per_frame = preview_framing.animated_points(scene, meshes, [1, 20, 40])
    assert per_frame.shape[0] == 3 and per_frame.shape[2] == 3
    assert np.abs(per_frame[0] - per_frame[1]).max() > 0.01      # the deformed mesh moves
    height = per_frame[0][:, 2].max() - per_frame[0][:, 2].min()
    assert 1.2 < height < 2.0                                     # about 20 MMD units x 0.08 m
    lo, hi = preview_framing.animated_bounds(scene, meshes, [1, 20, 40])
    assert np.all(lo <= per_frame.reshape(-1, 3).min(axis=0) + 1e-9)
    assert np.all(hi >= per_frame.reshape(-1, 3).max(axis=0) - 1e-9)


def test_stick_figure_for_a_bare_armature(scene):
    obj = create_standard_armature(bpy.context, with_mannequin=False)
    assert preview_framing.dancer_meshes(obj) == []
    made = preview_framing.ensure_stick_figure(obj, scene)
    deform = [b for b in obj.data.bones if b.use_deform and b.length > 1e-6]
    assert len(made) == len(deform)
    bpy.context.view_layer.update()
    for stick in made[:5]:
        bone = obj.data.bones[stick.parent_bone]
        head = obj.matrix_world @ bone.head_local
        tail = obj.matrix_world @ bone.tail_local
        centre = sum((stick.matrix_world @ v.co for v in stick.data.vertices), start=head * 0) / len(stick.data.vertices)
        assert (centre - (head + tail) / 2).length < 0.35 * bone.length + 1e-6   # the box sits on its bone
    assert preview_framing.ensure_stick_figure(obj, scene) == made or set(preview_framing.dancer_meshes(obj)) == set(made)


@pytest.mark.parametrize("start,anchor,fps", [(16, 1.0, 10.0), (17, 1.0, 10.0), (1, None, 6.0), (5, 3.0, 30.0)])
def test_preview_frames_sit_on_the_songs_frame_grid(start, anchor, fps):
    settings = preview.PreviewSettings(fps=fps)
    frames, step = preview.preview_frames(start, 200, 30.0, settings, anchor=anchor)
    assert step == round(30.0 / fps)
    assert frames[0] >= start and frames[0] - start < step and frames[-1] <= 200 and 200 - frames[-1] < step
    assert all(b - a == step for a, b in zip(frames, frames[1:]))
    base = start if anchor is None else anchor
    assert all((f - base) % step == 0 for f in frames)
    short, _ = preview.preview_frames(start, 200, 30.0, preview.PreviewSettings(fps=fps, max_seconds=1.0),
                                      anchor=anchor)
    assert short[-1] < start + 30 and len(short) >= 1


def test_contact_sheet_tiles_downscaled_frames(scene, tmp_path):
    frames = []
    for k in range(7):
        img = np.zeros((40, 60, 3), np.float32)
        img[..., 0] = k / 6.0
        img[..., 1] = np.linspace(0, 1, 60)[None, :]
        img[10:20, 5 * k:5 * k + 8, 2] = 1.0
        path = tmp_path / f"f{k}.png"
        preview_media.write_png(path, img)
        frames.append(path)
    size = preview_media.write_contact_sheet(frames, tmp_path / "sheet.png", count=4, columns=2, scale=0.5, gap=2)
    sheet = preview_media.read_png(tmp_path / "sheet.png")
    assert size == (2 * 30 + 3 * 2, 2 * 20 + 3 * 2) and sheet.shape[:2] == (size[1], size[0])
    chosen = [0, 2, 4, 6]                                  # evenly spaced over 7 frames
    for tile_index, k in enumerate(chosen):
        r, c = divmod(tile_index, 2)
        tile = sheet[2 + r * 22:2 + r * 22 + 20, 2 + c * 32:2 + c * 32 + 30, :3]
        source = preview_media.read_png(frames[k])[..., :3].reshape(20, 2, 30, 2, 3).mean(axis=(1, 3))
        assert np.abs(tile - source).max() < 2.5 / 255


def test_mp4_muxes_the_song_where_blender_has_audio(scene, tmp_path):
    frames = []
    for k in range(12):
        img = np.full((48, 64, 3), 0.2, np.float32)
        img[:, 4 * k:4 * k + 6, 0] = 1.0
        path = tmp_path / f"frame_{k:04d}.png"
        preview_media.write_png(path, img)
        frames.append(path)
    write_song(tmp_path / "song.wav", bpm=120.0, bars=2)
    with_audio = preview_media.encode_mp4(frames, tmp_path / "clip.mp4", fps=6.0, resolution=(64, 48),
                                    audio_path=tmp_path / "song.wav", audio_offset_seconds=0.5)
    tracks = dict(mp4_tracks(tmp_path / "clip.mp4"))
    assert tracks["vide"] == pytest.approx(2.0, abs=0.2)
    assert with_audio == preview_media.audio_supported() == ("soun" in tracks)
    if with_audio:
        assert tracks["soun"] == pytest.approx(2.0, abs=0.3)   # the song is cut to the frames
    assert len(bpy.data.scenes) == 1 and not bpy.data.sounds  # the temporary scene is gone
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_render_preview_of_a_vmd_imports_it_onto_the_standard_mannequin(scene, tmp_path):
    obj = _dancer(T=45, seed=5)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.machinedancing.export_vmd(filepath=str(tmp_path / "moves.vmd"))
    out = tmp_path / "out"
    proc = _run([tmp_path / "moves.vmd", "-o", out, "--resolution", "96x72", "--fps", "10", "--no-mp4",
                 "--sheet-count", "0"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in out.iterdir()) == ["moves_frames"]
    frames = sorted((out / "moves_frames").glob("*.png"))
    assert len(frames) == 15
    masks = [silhouette(preview_media.read_png(p)) for p in frames]
    assert all(m.sum() > 50 for m in masks)
    assert np.logical_xor(masks[0], masks[7]).sum() > 20


def test_render_preview_refuses_an_unreadable_song(dance_blend, tmp_path):
    bad = tmp_path / "noise.wav"
    bad.write_text("not audio\n" * 100)
    out = tmp_path / "out"
    proc = _run([dance_blend, "-o", out, "--audio", bad, "--resolution", "64x48", "--max-seconds", "0.5"], tmp_path)
    if preview_media.audio_supported():
        assert proc.returncode == 2, proc.stderr[-2000:]
        lines = [ln for ln in proc.stderr.splitlines() if ": error:" in ln]
        assert len(lines) == 1 and "noise.wav" in lines[0] and "Traceback" not in proc.stderr
        assert not out.exists() or list(out.iterdir()) == []
    else:  # the PyPI bpy 4.2 module has no audio: the song is left out with a warning
        assert proc.returncode == 0 and "no audio support" in proc.stderr
