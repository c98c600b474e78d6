# SPDX-License-Identifier: GPL-3.0-or-later
"""A user's corrections of a beat grid: halve or double the tempo, move the bar starts by a beat, move
the beats by half a beat.

Used by ``beats --halve / --double / --shift-bars N / --shift-beats ±0.5`` (on a detected grid or an
edited beats file) and by the panel's correction buttons (on the timeline
markers).  Each returns a new :class:`~.beats.BeatGrid`; times of kept beats
never change.

* :func:`halve_tempo`: keeps the beats on bar positions 0 and ½ (beats 1 and 3
  in 4/4) and makes every two bars one (bars start at the old even-numbered bar
  starts), so a bar keeps four beats.
* :func:`double_tempo`: adds a beat half-way between every two beats; every old
  bar becomes two.
* :func:`shift_bars`: bar starts move ``beats`` beats later (positive) or
  earlier (negative), those from ``from_time`` on (all of them by default); the
  bar where the shift begins gets longer or shorter.
* :func:`shift_half_beat`: the beats from ``from_time`` on (all by default) move
  half a beat later (+1) or earlier (-1), each by half of the interval to the
  beat after it (the last beat: to the one before), keeping their positions in
  the bars (a bar start stays a bar start).  The interval where the shift
  begins gets half a beat longer or shorter; later then earlier gives the
  same grid back at a steady tempo.  A beat overrun by the moved ones is
  dropped, a gap of two beats gets a beat half-way.
"""
from __future__ import annotations

import numpy as np

from .beats import BEATS_PER_BAR, BeatGrid
from ..errors import BeatGridError

_TOL = 1e-6


def halve_tempo(grid: BeatGrid) -> BeatGrid:
    """Every other beat (bar positions 0 and ½), two old bars to a new one.

    Raises:
        BeatGridError: fewer than two bars would remain.
    """
    doubled = 2.0 * grid.positions
    keep = np.abs(doubled - np.round(doubled)) < _TOL
    if keep.sum() < 2:
        raise BeatGridError("too few beats to halve the tempo: the grid needs beats on the bar starts "
                            "and half-way through the bars")
    try:
        return BeatGrid(grid.times[keep], grid.positions[keep] / 2.0, source=grid.source)
    except BeatGridError as exc:
        raise BeatGridError(f"cannot halve the tempo: {exc}") from None


def double_tempo(grid: BeatGrid) -> BeatGrid:
    """A beat half-way between every two beats; each old bar becomes two."""
    times = np.empty(2 * grid.num_beats - 1)
    positions = np.empty_like(times)
    times[0::2], positions[0::2] = grid.times, 2.0 * grid.positions
    times[1::2] = 0.5 * (grid.times[:-1] + grid.times[1:])
    positions[1::2] = grid.positions[:-1] + grid.positions[1:]
    try:
        return BeatGrid(times, positions, source=grid.source)
    except BeatGridError as exc:
        raise BeatGridError(f"cannot double the tempo: {exc}") from None


def shift_bars(grid: BeatGrid, beats: int, *, from_time: float | None = None) -> BeatGrid:
    """Bar starts ``beats`` beats later (> 0) or earlier (< 0): those at or after ``from_time`` s
    (all by default).

    A bar start moved past an end is dropped; where four or more beats then lie beyond the
    first or last bar start, bars of four continue there (4/4 goes on).

    Raises:
        BeatGridError: ``beats`` is 0, no beat at or after ``from_time``, or fewer than two bars.
    """
    beats = int(beats)
    if beats == 0:
        raise BeatGridError("shift the bar starts by a number of beats other than 0 (e.g. 1 or -1)")
    n = grid.num_beats
    first = 0 if from_time is None else int(np.searchsorted(grid.times, from_time - _TOL))
    if first >= n:
        raise BeatGridError(f"no beat at or after {from_time:g} s to shift the bars from")
    starts = np.flatnonzero(grid.is_bar_start())
    moved = starts[starts >= first] + beats
    new = sorted(set(starts[starts < first].tolist()) | set(moved[(moved >= 0) & (moved < n)].tolist()))
    if not new:
        raise BeatGridError("after the shift no beat starts a bar")
    while new[0] - BEATS_PER_BAR >= 0:
        new.insert(0, new[0] - BEATS_PER_BAR)
    while new[-1] + BEATS_PER_BAR <= n - 1:
        new.append(new[-1] + BEATS_PER_BAR)
    try:
        return BeatGrid.from_beats(grid.times, np.array(new), source=grid.source)
    except BeatGridError as exc:
        raise BeatGridError(f"cannot shift the bar starts: {exc}") from None


def shift_half_beat(grid: BeatGrid, direction: int, *, from_time: float | None = None) -> BeatGrid:
    """The beats at or after ``from_time`` s (all by default) half a beat later (``direction`` +1) or
    earlier (-1); see the module doc.

    Raises:
        BeatGridError: ``direction`` not ±1, no beat at or after ``from_time``, or fewer than two bars.
    """
    if direction not in (1, -1):
        raise BeatGridError("shift the beats by half a beat: +0.5 (later) or -0.5 (earlier)")
    times, bars = grid.times, grid.is_bar_start()
    n = grid.num_beats
    first = 0 if from_time is None else int(np.searchsorted(times, from_time - _TOL))
    if first >= n:
        raise BeatGridError(f"no beat at or after {from_time:g} s to move by half a beat")
    step = np.diff(times)
    following = np.r_[step, step[-1]]                  # (B,) the interval to the next beat (the last: before)
    moved = times[first:] + 0.5 * direction * following[first:]
    moved_bars = bars[first:].copy()
    kept_t, kept_bars = list(times[:first]), list(bars[:first])
    if first > 0:
        local = float(np.median(step[max(0, first - 4):first]))     # the beat before the shift began
        while kept_t and moved[0] - kept_t[-1] < 0.25 * local:      # overrun by the moved beats: dropped,
            kept_t.pop()                                            # its bar start taken over
            moved_bars[0] |= kept_bars.pop()
        if kept_t and moved[0] - kept_t[-1] > 1.75 * local:         # a gap of two beats: one half-way
            kept_t.append(0.5 * (kept_t[-1] + moved[0]))
            kept_bars.append(False)
    try:
        return BeatGrid.from_beats(np.r_[kept_t, moved], np.r_[kept_bars, moved_bars].astype(bool),
                                   source=grid.source)
    except BeatGridError as exc:
        raise BeatGridError(f"cannot move the beats by half a beat: {exc}") from None
