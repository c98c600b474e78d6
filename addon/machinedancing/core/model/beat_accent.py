# SPDX-License-Identifier: GPL-3.0-or-later
"""Beat accent: a monotone warp of time within each beat, so the dance "hits" its beats.

A dancer slows into a pose on the beat and moves quickly between beats.  The
GP posterior-mean windows keep the poses of their vocabulary but smooth its
accents away (members disagree in timing), so the speed minima of a generated
dance fall anywhere in the beat.  The warp restores the accent at generation
time, without touching the poses: with u the song's beat coordinate (beat k of
the grid at u = k, linear in time between beats, linear beyond both ends), the
dance is evaluated at beat coordinate

    φ(u) = u − (α / 2π) · sin(2π u),        0 ≤ α ≤ 1,

instead of u.  φ maps every beat to itself and every half-beat to itself
(φ(k) = k, φ(k + ½) = k + ½), is monotone (φ' = 1 − α cos 2πu ≥ 1 − α ≥ 0), moves
no time by more than α / 2π of a beat, and keeps the mean speed: φ' = 1 − α on the
beat (the motion slows, and stops at α = 1) and 1 + α on the half-beat, and φ'
averages 1 over every beat, so the path travelled per beat is unchanged.  At α = 0
it is the identity (the paper's generation).

Shapes: T frames, B beats of the grid.
"""
from __future__ import annotations

import math

# numpy and .beats are imported where used: the CLI reads DEFAULT_BEAT_ACCENT for its help,
# and a bad input is refused before numpy loads

__all__ = ["DEFAULT_BEAT_ACCENT", "check_beat_accent", "warp_beat_phase", "accented_positions"]

#: α of generation unless told otherwise (``generate --beat-accent``, the panel's "Beat accent"),
#: chosen by the measured comparison in docs/ARCHITECTURE.md ("On the beat: the beat accent").
DEFAULT_BEAT_ACCENT = 0.2


def check_beat_accent(alpha) -> float:
    """``alpha`` as a float in [0, 1]; ValueError naming the range otherwise."""
    try:
        a = float(alpha)
    except (TypeError, ValueError):
        a = float("nan")
    if not (math.isfinite(a) and 0.0 <= a <= 1.0):
        raise ValueError(f"beat accent must be a number from 0 (off) to 1 (a stop on every beat), got {alpha!r}")
    return a


def warp_beat_phase(u, alpha: float):
    """φ(u) = u − (α / 2π) sin(2π u) of beat coordinates ``u`` (any shape): see the module docstring."""
    import numpy as np

    u = np.asarray(u, dtype=float)
    a = check_beat_accent(alpha)
    if a == 0.0:
        return u.copy()
    return u - (a / (2.0 * math.pi)) * np.sin(2.0 * math.pi * u)


def accented_positions(grid, times, alpha: float):
    """Bar positions ``(T,)`` at which the dance is evaluated at song ``times (T,)`` seconds.

    ``grid`` is a ``beats.BeatGrid``.  At α = 0 this is ``grid.time_to_position(times)``;
    otherwise each time's beat coordinate (``grid.time_to_beat``) is warped by
    :func:`warp_beat_phase` and mapped to its bar position (``grid.beat_to_position``), so
    beats stay beats, bar lines stay bar lines, and the result is non-decreasing in time.
    """
    import numpy as np

    a = check_beat_accent(alpha)
    if a == 0.0:
        return np.asarray(grid.time_to_position(times), dtype=float)
    return np.asarray(grid.beat_to_position(warp_beat_phase(grid.time_to_beat(times), a)), dtype=float)
