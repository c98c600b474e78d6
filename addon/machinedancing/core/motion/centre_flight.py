# SPDX-License-Identifier: GPL-3.0-or-later
"""The centre while no foot stands: a body in flight keeps its horizontal velocity and is not
pushed up.

While no sole point stands nothing can push the body: its horizontal velocity stays what it was
and its vertical acceleration is gravity's (downward).  A generated dance, averaging many dancers,
moves its centre on such frames as if a foot pushed it (a bounce at the knees while both feet glide,
a lurch sideways): what EDGE's PFC counts (:mod:`..evaluation.foot_measures`).
:func:`flight_offsets` moves the centre on every run of frames on which no sole point stands, between
two frames on which one does, onto a path that needs no push:

* horizontally the straight line between the centre on the run's two standing frames (constant
  velocity);
* vertically the least concave majorant of the centre's height over the run and its two standing
  frames (the lowest path that never goes below the centre's own and never accelerates upward): the
  body goes no lower than before, so no sole sinks through the floor; where the motion dips and comes
  back up without support, the body stays up, as after a small hop, and the feet leave the floor.

The change is zero on the standing frames, so every standing foot stays where it is; the speed changes
on them (a push-off, a landing), where a foot stands to give it.  A run touching either end of the
motion has no standing frame on that side and is left as it is.  A real jump is already such a path
(gravity pulls, nothing pushes), so it keeps its shape; where the floor's pin (the lowest sole on the
floor at every frame) had pulled a jumping body down to the floor, its tucked feet with it, the flight
lifts it back up.

Shapes: T frames; centre ``(T, 3)`` (MMD units, +Y up); ``free (T,)`` bool.
"""
from __future__ import annotations

import numpy as np

from ..runs import true_runs

__all__ = ["concave_majorant", "flight_offsets"]


def concave_majorant(y) -> np.ndarray:
    """(n,) the least concave majorant of ``y (n,)`` on the points 0 .. n-1: the upper convex hull
    of the points, linear between its vertices."""
    y = np.asarray(y, dtype=float)
    hull: list[int] = []
    for i in range(y.size):
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            if (y[i1] - y[i0]) * (i - i0) <= (y[i] - y[i0]) * (i1 - i0):     # i1 on or below the chord i0-i
                hull.pop()
            else:
                break
        hull.append(i)
    return np.interp(np.arange(y.size), hull, y[hull])


def flight_offsets(centre, free) -> np.ndarray:
    """(T, 3) what to add to ``centre (T, 3)`` so that on every run of ``free (T,)`` frames between
    two standing ones it keeps a constant horizontal velocity and never accelerates upward (module
    docstring); zero on every standing frame and on runs touching either end."""
    centre = np.asarray(centre, dtype=float)
    free = np.asarray(free, dtype=bool)
    if centre.ndim != 2 or centre.shape[1] != 3 or free.shape != centre.shape[:1]:
        raise ValueError(f"centre must be (T, 3) and free (T,), got {centre.shape} and {free.shape}")
    out = np.zeros_like(centre)
    for a, b in zip(*true_runs(free)):
        if a == 0 or b == free.size:
            continue
        seg = centre[a - 1:b + 1]                                   # the run and its two standing frames
        u = np.linspace(0.0, 1.0, seg.shape[0])[:, None]
        line = seg[0] + u * (seg[-1] - seg[0])
        out[a - 1:b + 1, [0, 2]] = (line - seg)[:, [0, 2]]
        out[a - 1:b + 1, 1] = concave_majorant(seg[:, 1]) - seg[:, 1]
    return out
