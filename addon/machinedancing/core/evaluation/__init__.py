# SPDX-License-Identifier: GPL-3.0-or-later
"""Evaluation: metrics, baselines, the protocol and its report."""
