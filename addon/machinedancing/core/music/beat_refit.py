# SPDX-License-Identifier: GPL-3.0-or-later
"""Leave-one-song-out: the tracker's fitted weights refitted without the song they are scored on.

The weights of the phase decision were chosen by looking at the charted songs
and the stress songs.  :data:`FITTED` names them with the values searched; a
*fit* (:func:`fit`) picks the combination with the best mean objective
(:func:`objective`: the mean of the best beat F and the downbeat F) over a set
of songs, the tracker's defaults first, so a combination replaces them only
by doing strictly better.  :func:`leave_one_out` scores every charted song with
the combination fitted on the *other* charted songs and every stress song
(synthesised, known beats, in every fold): a weight that only helps the song
it was tuned on shows there as a loss.

Every combination tracks every song once (``beat_tracking.track`` on features
computed once per song): ``len(candidates())`` × songs decodings.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from .beat_evidence import SongFeatures
from .beat_tracking import TrackerSettings, track

#: The fitted weights (``TrackerSettings`` field, or field.subfield) and the values the fit searches.
FITTED = {
    "phase.backbeat": (0.0, 0.5, 1.0, 2.0),
    "phase.low": (0.0, 0.5),
    "skip_cost": (6.0, 12.0),
}


def setting_value(settings: TrackerSettings, name: str) -> float:
    """The value of ``name`` (a key of :data:`FITTED`) in ``settings``."""
    obj = settings
    for part in name.split("."):
        obj = getattr(obj, part)
    return float(obj)


def with_value(settings: TrackerSettings, name: str, value: float) -> TrackerSettings:
    """``settings`` with ``name`` (``field`` or ``field.subfield``) set to ``value``."""
    head, _, rest = name.partition(".")
    if not rest:
        return replace(settings, **{head: value})
    return replace(settings, **{head: replace(getattr(settings, head), **{rest: value})})


def candidates(base: TrackerSettings = TrackerSettings()) -> list[TrackerSettings]:
    """Every combination of the :data:`FITTED` values, ``base`` first (whatever its values)."""
    out = [base]
    for values in itertools.product(*FITTED.values()):
        settings = base
        for name, value in zip(FITTED, values):
            settings = with_value(settings, name, value)
        if settings != base:
            out.append(settings)
    return out


def describe(settings: TrackerSettings) -> str:
    """The fitted values of ``settings`` in one line, e.g. ``backbeat 1, low 0, bar_snare 0.5, skip_cost 6``."""
    return ", ".join(f"{name.rsplit('.', 1)[-1]} {setting_value(settings, name):g}" for name in FITTED)


@dataclass(frozen=True)
class Case:
    """A song the fit scores: its name, features and reference BeatGrid."""

    name: str
    features: SongFeatures
    reference: object


def objective(scores) -> float:
    """The mean of a song's best beat F and its downbeat F (0 for no bars)."""
    return 0.5 * (scores.beat_f_best + (scores.downbeat_f or 0.0))


def scores_of(case: Case, settings: TrackerSettings):
    """BeatScores of the tracker with ``settings`` on ``case`` (all zero when nothing is tracked)."""
    from .beat_evaluation import score_beats
    from .beats import BeatGrid
    from ..errors import BeatGridError

    found = track(case.features, settings)
    try:
        grid = BeatGrid.from_beats(found.times, found.bar_positions == 0)
    except (AttributeError, BeatGridError):            # None, or no two bars
        return score_beats(np.zeros(0), np.zeros(0), 1.0, case.reference)
    return score_beats(grid.times, grid.bar_starts(), found.tempo_bpm, case.reference)


def score_table(cases: list[Case], settings: list[TrackerSettings], progress=None) -> list[list]:
    """[candidate][case] BeatScores; ``progress(fraction, message)`` or None."""
    table = []
    for i, s in enumerate(settings):
        if progress is not None:
            progress(i / len(settings), f"refit {i + 1}/{len(settings)}")
        table.append([scores_of(c, s) for c in cases])
    return table


def fit(table: list[list], columns) -> int:
    """Index of the candidate (row of ``table``) with the best mean :func:`objective` over ``columns``;
    the first of equals (the defaults come first)."""
    columns = list(columns)
    means = [np.mean([objective(row[j]) for j in columns]) for row in table]
    best = max(means)
    return next(i for i, m in enumerate(means) if m >= best - 1e-12)


@dataclass(frozen=True)
class HeldOut:
    """One charted song scored with the weights fitted without it."""

    name: str
    settings: TrackerSettings
    scores: object


def leave_one_out(songs: list[Case], stress: list[Case], progress=None,
                  base: TrackerSettings = TrackerSettings()) -> tuple[list[HeldOut], TrackerSettings]:
    """Each of ``songs`` scored with the :data:`FITTED` weights fitted on the other songs and on ``stress``
    (needs two songs or more), and the weights fitted on all of them."""
    settings = candidates(base)
    table = score_table(songs + stress, settings, progress)
    n = len(songs)
    stress_columns = range(n, n + len(stress))
    held = []
    for k, case in enumerate(songs):
        chosen = fit(table, [j for j in range(n) if j != k] + list(stress_columns))
        held.append(HeldOut(case.name, settings[chosen], table[chosen][k]))
    return held, settings[fit(table, range(n + len(stress)))]
