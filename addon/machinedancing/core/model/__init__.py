# SPDX-License-Identifier: GPL-3.0-or-later
"""The model: windows, GP vocabularies, the HMM, blending."""
