# SPDX-License-Identifier: GPL-3.0-or-later
"""How each bar's window is rendered into poses, bar by bar, so that any stretch of bars can be
rendered again on its own and match the whole song's rendering there.

A :class:`BarRendering` says, per bar of the song (N bars, ``generation.song_bars``):

* ``vocab (N,)``: the vocabulary of the bar's window;
* ``seed (N,)`` and ``draw (N,)``: the window's posterior draw (variation > 0) comes from
  ``numpy.random.default_rng([seed, draw])``: its own generator, so a window does not depend on the
  draws of the bars before it.  ``draw`` is the bar's index in the song, or the index of the bar a
  copy was taken from (the same draw again);
* ``mirror (N,)``: the window is mirrored left ↔ right (``skeleton.mirrored_pose``);
* ``vary (N,)``: the window is drawn with at least ``song_plan.VARY_VARIATION`` (a varied repeat).

:func:`render_windows` gives the windows' poses at their frames; :func:`render_span` the
cross-faded poses of a span of frames from the windows that cover it (``blend``), the same as the
whole song's where the span's windows are all the song's windows there.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import beat_accent as beat_accent_mod, blend
from .song_plan import VARY_VARIATION
from ..motion.skeleton import mirrored_pose

__all__ = ["BarRendering", "render_windows", "render_span", "frame_positions"]


@dataclass(frozen=True)
class BarRendering:
    """Per bar of the song: vocab, seed, draw (int64 (N,)); mirror, vary (bool (N,)) (module doc)."""

    vocab: np.ndarray
    seed: np.ndarray
    draw: np.ndarray
    mirror: np.ndarray
    vary: np.ndarray

    @classmethod
    def of_path(cls, path, seed: int, mirror=None, vary=None) -> "BarRendering":
        path = np.asarray(path, dtype=np.int64)
        n = path.size
        none = np.zeros(n, dtype=bool)
        return cls(vocab=path.copy(), seed=np.full(n, int(seed), dtype=np.int64), draw=np.arange(n, dtype=np.int64),
                   mirror=none.copy() if mirror is None else np.asarray(mirror, dtype=bool).copy(),
                   vary=none.copy() if vary is None else np.asarray(vary, dtype=bool).copy())

    def __len__(self) -> int:
        return int(self.vocab.size)

    def with_bars(self, index, **values) -> "BarRendering":
        """A copy with ``values`` (field -> value or (len(index),) array) set at bar indices ``index``."""
        arrays = {name: getattr(self, name).copy() for name in ("vocab", "seed", "draw", "mirror", "vary")}
        for name, value in values.items():
            arrays[name][np.asarray(index, dtype=np.int64)] = value
        return replace(self, **arrays)


def frame_positions(grid, frames, fps: float, accent: float) -> np.ndarray:
    """(T,) the (accented) bar positions of frames ``frames (T,)`` at ``fps`` (``beat_accent``)."""
    return beat_accent_mod.accented_positions(grid, np.asarray(frames, dtype=float) / fps, accent)


def render_windows(model, rendering: BarRendering, index, frames, *, variation: float):
    """The poses of the windows of bars ``index (W,)`` (indices into the song's bars) at their frames.

    ``frames``: per window ``(frame_index (T_n,), t (T_n,))`` (``blend.window_frames``).
    Returns the list of (T_n, 79) poses.
    """
    out = []
    for n, (_, t) in zip(np.asarray(index, dtype=np.int64), frames):
        if t.size == 0:
            out.append(np.zeros((0, 79)))
            continue
        own = variation if not rendering.vary[n] else max(variation, VARY_VARIATION)
        rng = np.random.default_rng([int(rendering.seed[n]), int(rendering.draw[n])]) if own > 0 else None
        pose = model.window_poses(int(rendering.vocab[n]), t, variation=own, rng=rng)
        out.append(mirrored_pose(pose) if rendering.mirror[n] else pose)
    return out


def render_span(model, rendering: BarRendering, bars, grid, first: int, last: int, *, fps: float,
                accent: float, variation: float) -> np.ndarray:
    """(last − first + 1, 79) the cross-faded poses of frames ``first .. last`` from the windows of
    the song's ``bars (N,)`` that cover them (the song's first / last window also holds the frames
    before / after it, as the whole song's blend does)."""
    frames = np.arange(first, last + 1)
    positions = frame_positions(grid, frames, fps, accent)
    lo = int(np.searchsorted(bars, int(np.floor(positions[0] - blend.WINDOW_END)), side="left"))
    hi = int(np.searchsorted(bars, int(np.ceil(positions[-1] - blend.WINDOW_START)), side="right"))
    lo, hi = max(lo, 0), min(max(hi, lo + 1), bars.size)
    index = np.arange(lo, hi)
    windows = blend.window_frames(positions, bars[index])
    poses = render_windows(model, rendering, index, windows, variation=variation)
    return blend.blend_windows(frames.size, windows, poses)
