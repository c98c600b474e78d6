# SPDX-License-Identifier: GPL-3.0-or-later
"""The plan of a song's dance: what its music asks of each bar, before any move is chosen.

A :class:`SongPlan` is made from the song's structure (``music.song_structure``) and the
user's :class:`Direction`; Viterbi and the windows then follow it:

* ``copy_of (N,)``: the earlier bar whose move each bar is asked to take (repeated music; −1: new
  music); Viterbi favours it strongly (``hmm.varied_viterbi``).  Off with
  ``Direction.follow_repeats`` = False.
* ``groups (N,)`` or None: the section letter of each bar (an int; None when repeats are not
  followed): moves of sections of other letters cost more, so contrasting sections get
  different sets of moves.
* ``intensity (N,)`` in [0, 1] or None: how intense each bar is within the song, which the
  moves' energy follows (``music_link``); None with ``Direction.follow_energy`` = False.
* ``recall (N, N)`` ≥ 0 or None: ``[n, m]`` how much bar n's music recalls the earlier bar m's
  (m ≤ n − :data:`RECALL_MIN_LAG`; 1 − context distance / :data:`RECALL_DISTANCE`, clipped at 0):
  similar music asks for similar moves, where it does not repeat closely enough to copy.
* ``repeat_mode``: how a bar that did take its first occurrence's move is rendered
  (:meth:`SongPlan.renderings`): ``"same"`` the same move; ``"mirror"`` its mirror image, every
  other occurrence (the second, the fourth, ...); ``"vary"`` the same vocabulary with
  a posterior draw of its own (``Model.window_poses`` with at least :data:`VARY_VARIATION`).

Later edits of the dance bar by bar (a user's sections, a move kept) change the plan, not the
decoder.  Shapes: N bars of the song (``generation.song_bars``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["REPEAT_MODES", "VARY_VARIATION", "Direction", "SongPlan", "plan_song", "check_repeat_mode"]

#: How repeated music is danced: the same move, its mirror image, or a variation of it.
REPEAT_MODES = ("same", "mirror", "vary")
#: The variation a varied repeat is drawn with at least (``Model.window_poses``).
VARY_VARIATION = 0.6
#: Context distance (``song_structure``, about 2 for two typical bars) under which a bar recalls another.
RECALL_DISTANCE = 1.6
#: Bars recall bars at least this far back.
RECALL_MIN_LAG = 1


def check_repeat_mode(mode: str) -> str:
    if mode not in REPEAT_MODES:
        raise ValueError(f"repeat mode must be one of {', '.join(REPEAT_MODES)}, got {mode!r}")
    return mode


@dataclass(frozen=True)
class Direction:
    """How far the music directs the dance (the panel's and the CLI's switches).

    Attributes:
        follow_repeats: repeated music is danced with the moves of its first occurrence, and
            contrasting sections with different moves.
        repeat_mode: ``"same"``, ``"mirror"`` or ``"vary"`` (see the module doc).
        follow_energy: the moves' energy follows the music's intensity.
    """

    follow_repeats: bool = True
    repeat_mode: str = "same"
    follow_energy: bool = True

    def __post_init__(self):
        check_repeat_mode(self.repeat_mode)


#: Both switches off: the dance of the paper's HMM alone.
UNDIRECTED = Direction(follow_repeats=False, follow_energy=False)


@dataclass(frozen=True)
class SongPlan:
    """What the music asks of each bar (see the module doc).  ``structure`` is the analysis it came
    from (``song_structure.SongStructure``, or None)."""

    copy_of: np.ndarray
    groups: np.ndarray | None
    intensity: np.ndarray | None
    repeat_mode: str = "same"
    recall: np.ndarray | None = None
    structure: object = None

    @property
    def num_bars(self) -> int:
        return int(self.copy_of.size)

    def copied(self, path: np.ndarray) -> np.ndarray:
        """(N,) bool: the bars whose vocabulary in ``path (N,)`` is their first occurrence's."""
        path = np.asarray(path)
        src = self.copy_of
        return (src >= 0) & (path == path[np.maximum(src, 0)])

    def renderings(self, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mirrored (N,), varied (N,)) bool: how each bar of ``path`` is rendered (module doc)."""
        copied = self.copied(path)
        mirrored = np.zeros(copied.size, dtype=bool)
        if self.repeat_mode == "mirror":             # the 2nd, 4th, ... occurrence of a music, in time order
            seen: dict = {}
            for n in np.flatnonzero(copied):
                k = seen[self.copy_of[n]] = seen.get(self.copy_of[n], 0) + 1
                mirrored[n] = k % 2 == 1
        varied = copied if self.repeat_mode == "vary" else np.zeros(copied.size, dtype=bool)
        return mirrored, varied


def plan_song(structure, direction: Direction, num_bars: int) -> SongPlan:
    """The plan of ``num_bars`` bars from ``structure`` (a ``SongStructure`` of those bars, or None:
    nothing asked) and the user's ``direction``."""
    none = np.full(num_bars, -1, dtype=np.int64)
    if structure is None:
        return SongPlan(copy_of=none, groups=None, intensity=None)
    if len(structure) != num_bars:
        raise ValueError(f"the song's structure has {len(structure)} bars, the dance {num_bars}")
    intensity = np.asarray(structure.intensity, dtype=float) if direction.follow_energy else None
    if not direction.follow_repeats:
        return SongPlan(copy_of=none, groups=None, intensity=intensity, structure=structure)
    copy_of = np.asarray(structure.repeat_of, dtype=np.int64)
    letters = {}
    groups = np.zeros(num_bars, dtype=np.int64)
    for section in structure.sections:
        groups[section.start:section.stop] = letters.setdefault(section.letter, len(letters))
    return SongPlan(copy_of=copy_of, groups=groups, intensity=intensity, repeat_mode=direction.repeat_mode,
                    recall=recall_weights(structure.context), structure=structure)


def recall_weights(context: np.ndarray, *, distance: float = RECALL_DISTANCE,
                   min_lag: int = RECALL_MIN_LAG) -> np.ndarray:
    """(N, N) ``[n, m]`` = max(0, 1 − context[n, m] / distance) for m ≤ n − min_lag, else 0."""
    c = np.asarray(context, dtype=float)
    w = np.clip(1.0 - c / distance, 0.0, None)
    w[~np.isfinite(w)] = 0.0
    return np.tril(w, -min_lag)
