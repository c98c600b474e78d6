# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation: is the model better than cut-and-paste? (fourth stage).

Takes in: a training manifest's dances (``folds``: baked once, split into folds) and a
way to train the model per fold.
Gives out: the numbers of every method on every fold (``protocol``, with ``methods``:
the model, ``baselines``, the real dance; measured by ``metrics``), the targets it
checks, whole-song checks of generated dances (``song_checks``) and of whether they follow the
music's structure (``structure_checks``, measured by ``structure_measures`` and the replaced-music
probe ``music_replacement``), and the report
(``report``: report.md, results.json, the ``figures``).
"""
