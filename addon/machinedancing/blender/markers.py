# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat markers on the timeline <-> ``core.music.beats.BeatGrid``.

"Detect beats" writes one timeline marker per beat: bar starts are named
``Bar 1``, ``Bar 2``, ... and the other beats ``1.2``, ``1.3``, ``1.4`` (bar.beat),
so downbeats stand out on the timeline; a beat the tracker is unsure of gets a
``?`` (``Bar 12?``, ``12.3?``: listen there); a bar the Direct part locked is named
``Bar 5 (locked)`` (:func:`mark_locked_bars`).  Before generating, the user may move,
delete or add markers: every marker is a beat, and a marker whose name starts
with "bar" (any case) starts a bar.  With no such marker at all, every fourth
marker from the first starts a bar (4/4).  Markers are on whole frames, so
beat times are rounded to the frame (1/30 s at 30 fps).

Song time ↔ frame: ``t = (frame - time_zero_frame) / fps`` where
``time_zero_frame`` is the sound strip's start frame (or the panel's "song
starts at" for a file).

Corrections (:func:`edit_markers`: halve or double the tempo, move the bar starts
by a beat, move the beats by half a beat, ``core.music.beat_edits``) work on the
markers in place: a marker on a beat that stays is kept and renamed (keeping its
``?``), markers of dropped beats are removed, new beats get new markers (the
beats moved were listened to: no ``?``), and every name follows the new bars.  A ``(locked)``
stays on a marker that is still a bar start at the same frame, as it does through Detect beats.
"""
from __future__ import annotations

import re

import numpy as np

from ..core.errors import BeatGridError

_OURS = re.compile(r"^(bar -?\d+|-?\d+\.\d+)\??( \(locked\))?$", re.IGNORECASE)
#: Ends the name of a beat marker the tracker is unsure of.
UNSURE_MARK = "?"
#: Ends the name of a bar marker whose bar the Direct part locked (after any ``?``: ``Bar 5? (locked)``).
LOCK_MARK = " (locked)"
_DOWNBEAT = re.compile(r"^\s*bar", re.IGNORECASE)


def scene_fps(scene) -> float:
    """Frames per second of the scene (fps / fps_base)."""
    return scene.render.fps / scene.render.fps_base


def is_beat_marker_name(name: str) -> bool:
    """Whether a marker name is one Detect beats writes (``Bar 3`` or ``3.2``, either with a ``?``)."""
    return bool(_OURS.match(name))


def _without_lock(name: str) -> str:
    return name[:-len(LOCK_MARK)] if name.endswith(LOCK_MARK) else name


def is_unsure_name(name: str) -> bool:
    """Whether a beat marker's name says the tracker was unsure of it (``Bar 12?``, ``12.3? (locked)``)."""
    return _without_lock(name).endswith(UNSURE_MARK)


def _locked_frames(scene) -> list[int]:
    return [m.frame for m in scene.timeline_markers if is_beat_marker_name(m.name) and m.name.endswith(LOCK_MARK)]


def mark_locked_bars(scene, frames) -> int:
    """Name the bar markers within a frame of ``frames`` (the locked bars' start frames) with
    :data:`LOCK_MARK`, and no other marker; markers not ours are left alone.  Returns how many are marked."""
    wanted = np.asarray(sorted(frames), dtype=float)
    marked = 0
    for m in scene.timeline_markers:
        if not is_beat_marker_name(m.name):
            continue
        base = _without_lock(m.name)
        locked = bool(_DOWNBEAT.match(base)) and wanted.size > 0 and float(np.min(np.abs(wanted - m.frame))) <= 1.0
        name = base + LOCK_MARK if locked else base
        if m.name != name:
            m.name = name
        marked += locked
    return marked


def beat_markers(scene) -> list:
    """All timeline markers, sorted by frame (every marker is a beat)."""
    return sorted(scene.timeline_markers, key=lambda m: (m.frame, m.name))


def markers_to_grid(scene, time_zero_frame: float, fps: float | None = None):
    """The beat grid of the scene's timeline markers.

    Args:
        scene: the scene whose ``timeline_markers`` are the beats.
        time_zero_frame: frame at which the song's time 0 plays.
        fps: frames per second (the scene's when None).

    Returns:
        ``BeatGrid`` with times in song seconds.

    Raises:
        BeatGridError: fewer than two bars of markers (the message says what to do).
    """
    from ..core.music.beats import BEATS_PER_BAR, BeatGrid

    fps = fps or scene_fps(scene)
    markers = beat_markers(scene)
    frames, flags = [], []
    for m in markers:
        if frames and m.frame == frames[-1]:  # two markers on one frame: one beat
            flags[-1] = flags[-1] or bool(_DOWNBEAT.match(m.name))
            continue
        frames.append(m.frame)
        flags.append(bool(_DOWNBEAT.match(m.name)))
    hint = "press Detect beats, or add a timeline marker on each beat (name bar starts 'Bar ...')"
    if len(frames) < 2:
        raise BeatGridError(f"the timeline has {len(frames)} beat marker(s), fewer than two bars of beats; {hint}")
    flags = np.array(flags)
    if not flags.any():
        flags = (np.arange(len(frames)) % BEATS_PER_BAR) == 0
    times = (np.array(frames, dtype=float) - time_zero_frame) / fps
    try:
        return BeatGrid.from_beats(times, flags, source="timeline markers")
    except BeatGridError as exc:
        raise BeatGridError(f"{exc}; {hint}") from None


def marker_frame_range(scene) -> tuple[int, int] | None:
    """(first, last) frame of the timeline markers, or None without markers."""
    markers = beat_markers(scene)
    if not markers:
        return None
    return markers[0].frame, markers[-1].frame


def marker_names(grid, time_zero_frame: float, fps: float, unsure=None) -> list[tuple[int, str]]:
    """(frame, name) of each beat of ``grid``, one per frame: ``Bar N`` on bar starts, else ``N.k``, with
    :data:`UNSURE_MARK` after the beats flagged in ``unsure (B,)`` (if given).

    Bars are numbered from 1 at the first bar start at or after song time 0.
    """
    positions = np.asarray(grid.positions, dtype=float)
    times = np.asarray(grid.times, dtype=float)
    first_bar = grid.first_bar_from(0.0)
    flags = np.zeros(len(times), bool) if unsure is None else np.asarray(unsure, dtype=bool)
    out, used = [], set()
    for t, p, doubt in zip(times, positions, flags):
        frame = int(round(time_zero_frame + t * fps))
        if frame in used:
            continue
        used.add(frame)
        bar = int(np.floor(p + 1e-6))
        beat = int(round((p - bar) * 4)) + 1
        number = bar - first_bar + 1
        name = f"Bar {number}" if abs(p - round(p)) < 1e-6 else f"{number}.{beat}"
        out.append((frame, name + UNSURE_MARK if doubt else name))
    return out


def unsure_markers(scene) -> list:
    """The beat markers the tracker was unsure of (named with :data:`UNSURE_MARK`), sorted by frame."""
    return [m for m in beat_markers(scene) if is_beat_marker_name(m.name) and is_unsure_name(m.name)]


def grid_to_markers(scene, grid, time_zero_frame: float, fps: float | None = None, unsure=None) -> int:
    """Replace the beat markers written before by one marker per beat of ``grid`` (``unsure (B,)``: the
    beats named with :data:`UNSURE_MARK`).

    Markers whose names are not ours (``Bar N`` / ``N.k``) are left alone.

    Returns:
        The number of markers written.
    """
    fps = fps or scene_fps(scene)
    locked = _locked_frames(scene)
    for m in list(scene.timeline_markers):
        if is_beat_marker_name(m.name):
            scene.timeline_markers.remove(m)
    names = marker_names(grid, time_zero_frame, fps, unsure)
    for frame, name in names:
        scene.timeline_markers.new(name, frame=frame)
    if locked:
        mark_locked_bars(scene, locked)
    return len(names)


def edit_markers(scene, edit, time_zero_frame: float, fps: float | None = None):
    """Apply ``edit(BeatGrid) -> BeatGrid`` to the beat markers in place (see the module doc).

    Raises:
        BeatGridError: fewer than two bars of markers, or an edit that cannot be made; the
            markers are then left as they were.

    Returns:
        The new BeatGrid.
    """
    fps = fps or scene_fps(scene)
    grid = edit(markers_to_grid(scene, time_zero_frame, fps))
    wanted = dict(marker_names(grid, time_zero_frame, fps))
    doubted = {m.frame for m in unsure_markers(scene)}
    locked = _locked_frames(scene)
    for m in beat_markers(scene):                  # every marker is a beat: keep one per wanted frame
        name = wanted.pop(m.frame, None)
        if name is None:
            scene.timeline_markers.remove(m)
        else:
            m.name = name + UNSURE_MARK if m.frame in doubted else name
    for frame, name in wanted.items():
        scene.timeline_markers.new(name, frame=frame)
    if locked:
        mark_locked_bars(scene, locked)
    return grid
