# SPDX-License-Identifier: GPL-3.0-or-later
"""MachineDancing's pure-Python core, one folder per stage in the order the data flows:

``motion`` (MMD motion files and poses) → ``music`` (songs, features, beats) → ``model``
(learning and generating dance) → ``evaluation`` (the model against baselines) → ``cli``
(the command line).  At the top only what every stage shares: ``errors`` (what reaches
the user), ``fileio`` (atomic output), ``manifest`` (training manifests), and ``pipeline``
(the entry points the CLI, the Blender operators and the scripts call).

Nothing under ``core`` imports ``bpy``; the Blender side lives in ``..blender``.
"""
