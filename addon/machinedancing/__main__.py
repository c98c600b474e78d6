# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m machinedancing …`` (with ``addon/`` on ``sys.path``)."""
import sys

from .core.cli import interrupt

interrupt.install()                # before the heavy imports: Ctrl-C is one line at any moment

from .core.cli.dispatch import main  # noqa: E402

sys.exit(main())
