# SPDX-License-Identifier: GPL-3.0-or-later
"""Ctrl-C (SIGINT) and SIGTERM in the CLI: one line, exit 130 (143), no traceback, at any moment.

:func:`install` runs first thing in ``python -m machinedancing``, and this module imports only
``os``, ``signal`` and ``sys``, so that an interrupt a few milliseconds in, in the middle of
writing an npz, or anywhere else ends the same way: the temporaries of the outputs being written
are removed, a commit of several outputs under way is finished first
(:func:`..fileio.when_not_committing`), and the process exits without unwinding (no
``KeyboardInterrupt`` traceback, no "Exception ignored in ZipFile.__del__").  Before Python runs
the first line of ``__main__`` (its own start-up, ~20 ms) an interrupt is Python's to report.
"""
from __future__ import annotations

import os
import signal
import sys

_FILEIO = __name__.rsplit(".", 2)[0] + ".fileio"      # machinedancing.core.fileio, imported when used


def install() -> None:
    """Handle SIGINT and SIGTERM as described above (the main thread of the CLI only)."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


def _on_signal(signum, frame) -> None:
    defer = getattr(sys.modules.get(_FILEIO), "when_not_committing", None)
    if defer is None:                   # fileio not (yet wholly) imported: nothing is being written
        _exit(signum)
    else:
        defer(lambda: _exit(signum))


def _exit(signum: int) -> None:
    abandon = getattr(sys.modules.get(_FILEIO), "abandon_temporaries", None)
    if abandon is not None:
        abandon()
    os.write(2, b"machinedancing: interrupted\n")
    os._exit(128 + signum)
