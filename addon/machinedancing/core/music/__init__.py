# SPDX-License-Identifier: GPL-3.0-or-later
"""Music: songs, their features and their beats."""
