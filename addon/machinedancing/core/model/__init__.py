# SPDX-License-Identifier: GPL-3.0-or-later
"""The model: learning dance from (poses, music, beats) and generating it (third stage).

Takes in: a training dance's poses and music features with its beat grid
(``training_data`` cuts them into ``windows``: 1.5-bar windows on one shared grid).
Gives out: a fitted model (``fitting``: ``standardization``, GP vocabularies by hard EM
in ``vocabulary`` / ``vocabulary_em`` / ``vocabulary_energy`` over ``gp`` and
``gp_posterior``, music clusters, ``hmm`` counts), saved and read as one ``.npz``
(``model_file``); for a new song's features and beats, a generated dance: poses
(T, 79) at the song's frames (``generation``: Viterbi over vocabularies, windows
cross-faded by ``blend``; ``energy`` measures how much they move).
"""
