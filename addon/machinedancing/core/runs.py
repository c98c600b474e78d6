# SPDX-License-Identifier: GPL-3.0-or-later
"""Runs of consecutive True in a mask: the one helper every stage uses (contacts and held feet,
free frames of the centre's flight, unsure beats, locked or free bars)."""
from __future__ import annotations

import numpy as np

__all__ = ["true_runs"]


def true_runs(mask) -> tuple[np.ndarray, np.ndarray]:
    """(starts (R,), stops (R,)) of the runs of True in ``mask (N,)``: run r is ``mask[starts[r]:stops[r]]``
    (stops exclusive)."""
    edges = np.diff(np.r_[0, np.asarray(mask, dtype=bool).astype(np.int8), 0])
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
