# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m machinedancing …`` (with ``addon/`` on ``sys.path``)."""
import os
import sys

import _signal   # signal's C half: `import signal` first imports enum, long enough for a Ctrl-C to land in


def _interrupted_while_starting(signum, frame):     # nothing imported, nothing written yet
    os.write(2, b"machinedancing: interrupted\n")
    os._exit(128 + signum)


_signal.signal(_signal.SIGINT, _interrupted_while_starting)    # first: Ctrl-C is one line at any moment
_signal.signal(_signal.SIGTERM, _interrupted_while_starting)

from .core.cli import interrupt  # noqa: E402

interrupt.install()                                          # the same, and the outputs' temporaries removed

from .core.cli.dispatch import main  # noqa: E402

sys.exit(main())
