# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line (``python -m machinedancing COMMAND``), last stage.

Takes in: command-line arguments.  Gives out: files (VMD, npz, model, report) and exit
codes (0 ok, 2 bad input, 130 interrupted).  ``dispatch`` builds the parser from one
module per stage's commands: ``motion`` (vmd, bake), ``mocap`` (convert, bake of a BVH),
``music`` (beats, evaluate-beats), ``model`` (train, generate, info), ``evaluation``
(evaluate); they call ``..pipeline`` and the stages.
"""
