# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthesised songs (core.music.synth) written as wav files, and sound strips holding them."""
from __future__ import annotations

import wave
from pathlib import Path

import numpy as np


def write_song(path: Path, *, bpm: float = 120.0, bars: int = 8, seed: int = 0, lead_in: float = 0.5):
    """Write a synthesised 4/4 song as 16-bit wav; return its true BeatGrid."""
    from machinedancing.core.music.synth import synthesize_song

    y, sr, grid = synthesize_song(bpm=bpm, bars=bars, sections=[0, 1], sr=22050, seed=seed, lead_in=lead_in)
    pcm = np.clip(np.round(y * 32767), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(pcm.tobytes())
    return grid


def add_sound_strip(scene, path: Path, frame_start: int = 1, name: str = "song"):
    """A sound strip playing ``path`` from ``frame_start`` (4.2 'sequences' / 4.4+ 'strips')."""
    import pytest

    ed = scene.sequence_editor or scene.sequence_editor_create()
    strips = ed.strips if hasattr(ed, "strips") else ed.sequences
    try:
        return strips.new_sound(name, str(path), 1, frame_start)
    except RuntimeError as exc:  # the PyPI bpy 4.2 module is built without Audaspace
        if "Audaspace" not in str(exc):
            raise
        pytest.skip(f"this bpy build cannot make sound strips ({exc}); the file source is tested instead")
