# SPDX-License-Identifier: GPL-3.0-or-later
"""``python -m machinedancing …`` (with ``addon/`` on ``sys.path``)."""
import sys

from .core.cli.dispatch import main

sys.exit(main())
